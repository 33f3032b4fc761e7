// ROC helpers, the trainer on small synthetic inputs (bad pairs, rects, pixel tables) and on the
// repository's real photos (held-out quality).
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_training.h"
#include "test_util.h"

namespace headloc {
namespace {

using skin_test::message;
using skin_test::random_bgr;
using skin_test::TempDir;
namespace fs = std::filesystem;

constexpr double kRateTol = 1e-12;

// Cell counts where cell i has i skin and (9 - i) non-skin pixels, score i (0..9) at 5 bits.
struct ToyCells {
  SkinCellCounts counts{5, false};
  std::vector<float> scores;
  ToyCells() {
    const cv::Mat px(1, 1, CV_8UC3);
    scores.assign(counts.skin().size(), -50.0f);
    for (int i = 0; i < 10; ++i) {
      // Cell index (b_q << 10) | (g_q << 5) | r_q with b_q = g_q = 0, r_q = i: R = 8 i.
      const cv::Mat p(1, 1, CV_8UC3, cv::Scalar(0, 0, 8 * i));
      for (int k = 0; k < i; ++k) counts.add_photo(p, cv::Mat(1, 1, CV_8UC1, cv::Scalar(255)));
      for (int k = 0; k < 9 - i; ++k) counts.add_photo(p, cv::Mat(1, 1, CV_8UC1, cv::Scalar(0)));
      scores[static_cast<size_t>(i)] = static_cast<float>(i);
    }
  }
};

TEST(SkinRoc, CurveThresholdsAndBestF1AgreeWithBruteForce) {
  const ToyCells toy;
  const std::vector<SkinRocPoint> roc = roc_curve(toy.counts, toy.scores);
  // Cell 0 has no skin but 9 non-skin pixels; all 10 cells have pixels.
  ASSERT_EQ(roc.size(), 10u);
  for (size_t k = 0; k < roc.size(); ++k) {
    const SkinRates r = rates_at(toy.counts, toy.scores, roc[k].threshold);
    EXPECT_NEAR(r.tp, roc[k].rates.tp, kRateTol);
    EXPECT_NEAR(r.fp, roc[k].rates.fp, kRateTol);
    if (k > 0) {
      EXPECT_LT(roc[k].threshold, roc[k - 1].threshold);
      EXPECT_GE(roc[k].rates.tpr(), roc[k - 1].rates.tpr());
      EXPECT_GE(roc[k].rates.fpr(), roc[k - 1].rates.fpr());
    }
  }
  double best = 0;
  for (double t = -1; t < 10; t += 0.5)
    best = std::max(best, rates_at(toy.counts, toy.scores, t).f1());
  EXPECT_NEAR(best_f1(roc).rates.f1(), best, kRateTol);
  EXPECT_GT(roc_auc(roc), 0.5);
  EXPECT_LT(roc_auc(roc), 1.0);
  // Hand-checked point: threshold 6.5 takes cells 7, 8, 9: TP = 24, FP = 3, FN = 21.
  const SkinRates r = rates_at(toy.counts, toy.scores, 6.5);
  EXPECT_EQ(r.tp, 24);
  EXPECT_EQ(r.fp, 3);
  EXPECT_EQ(r.fn, 21);
  EXPECT_NEAR(r.f1(), 48.0 / 72.0, kRateTol);
}

// "p<i><suffix>" (built with a stream: GCC 12 warns falsely on chained string concatenation).
std::string name_of(int i, const char* suffix) {
  std::ostringstream os;
  os << "p" << i << suffix;
  return os.str();
}

// Photos with a skin-coloured square (skin) on a blue-grey background.
void make_photo_set(const TempDir& dir, int n) {
  fs::create_directories(dir / "images");
  fs::create_directories(dir / "masks");
  cv::RNG rng(4);
  for (int i = 0; i < n; ++i) {
    cv::Mat img(40, 48, CV_8UC3);
    rng.fill(img, cv::RNG::NORMAL, cv::Scalar(150, 110, 90), cv::Scalar(12, 12, 12));
    cv::Mat skin(img.size(), CV_8UC1, cv::Scalar(0));
    const cv::Rect r(8 + i % 5, 6, 20, 20);
    cv::Mat patch = img(r);
    rng.fill(patch, cv::RNG::NORMAL, cv::Scalar(120, 150, 210), cv::Scalar(10, 10, 10));
    skin(r).setTo(255);
    save_image(dir / "images" / name_of(i, ".png"), img);
    save_image(dir / "masks" / name_of(i, "_gt.png"), skin);
  }
}

SkinTrainingInput input_of(const TempDir& dir) {
  SkinTrainingInput in;
  in.pairs = pair_skin_photos({dir / "images"}, {dir / "masks"}).pairs;
  return in;
}

TEST(SkinTraining, LearnsSyntheticSkinAndReportsOnTheTestSplit) {
  TempDir dir("train_synth");
  make_photo_set(dir, 12);
  SkinTrainingOptions o;
  o.test_share = 0.25;
  int progress_calls = 0;
  const SkinTrainingResult res =
      train_skin_model(input_of(dir), o, [&](const SkinProgress&) { ++progress_calls; });
  EXPECT_GT(progress_calls, 12);
  EXPECT_EQ(res.test_photos.size(), 3u);
  EXPECT_EQ(res.train_photos.size() + res.validation_photos.size(), 9u);
  EXPECT_EQ(res.report_split, "test");
  ASSERT_FALSE(res.scores.empty());
  EXPECT_EQ(res.scores.front().name, "trained model");
  // The default threshold spends the FPR budget of 0.15 (on held-out photos) on recall.
  constexpr double kMinTpr = 0.97, kMaxFpr = 0.2;
  EXPECT_GT(res.scores.front().pixels.tpr(), kMinTpr);
  EXPECT_LT(res.scores.front().pixels.fpr(), kMaxFpr);
  // The best-F1 rule separates the synthetic colours (they barely overlap).
  constexpr double kMinF1 = 0.9;
  SkinTrainingOptions f1 = o;
  f1.threshold_rule = SkinThresholdRule::kMedianOfFolds;
  f1.baselines = false;
  EXPECT_GT(train_skin_model(input_of(dir), f1).scores.front().pixels.f1(), kMinF1);
  EXPECT_EQ(res.scores.size(), 5u);  // + seed LR, seed rule, rule, rule + gray-world
  EXPECT_FALSE(res.roc.empty());
  EXPECT_FALSE(res.threshold_table.empty());
  EXPECT_EQ(res.model.training.photos, 9);
  // What it writes reads back.
  write_skin_model(res.model, dir / "m.yml");
  const SkinModel back = read_skin_model(dir / "m.yml");
  EXPECT_EQ(back.threshold, res.model.threshold);
  EXPECT_EQ(back.skin_counts, res.model.skin_counts);
}

TEST(SkinTraining, BadPairsAreSkippedOrStopAsChosen) {
  TempDir dir("train_bad");
  make_photo_set(dir, 6);
  save_image(dir / "masks" / "p2_gt.png", cv::Mat(10, 10, CV_8UC1, cv::Scalar(255)));
  SkinTrainingOptions o;
  o.test_share = 0;
  o.baselines = false;
  const SkinTrainingResult res = train_skin_model(input_of(dir), o);
  ASSERT_EQ(res.skipped.size(), 1u);
  EXPECT_NE(res.skipped[0].find("p2_gt.png: mask is 10x10"), std::string::npos) << res.skipped[0];
  EXPECT_EQ(res.model.training.skipped_photos, 1);
  o.on_bad_pair = BadPairPolicy::kStop;
  const std::string msg = message([&] { train_skin_model(input_of(dir), o); });
  EXPECT_NE(msg.find("p2_gt.png: mask is 10x10"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[stopping: on-bad-pair = stop]"), std::string::npos) << msg;
  // Nothing usable at all.
  for (int i = 0; i < 6; ++i)
    save_image(dir / "masks" / name_of(i, "_gt.png"), cv::Mat(40, 48, CV_8UC1, cv::Scalar(0)));
  o.on_bad_pair = BadPairPolicy::kSkip;
  EXPECT_MESSAGE_HAS([&] { train_skin_model(input_of(dir), o); }, "no usable training data");
}

TEST(SkinTraining, FromPixelTablesAndRects) {
  // Pixel table only: the threshold is chosen on held-back rows.
  SkinTrainingInput in;
  SkinPixelTable t;
  cv::RNG rng(6);
  for (int i = 0; i < 4000; ++i) {
    const bool skin = i % 4 == 0;
    const int b = skin ? rng.uniform(90, 130) : rng.uniform(100, 255);
    const int g = skin ? rng.uniform(120, 160) : rng.uniform(0, 255);
    const int r = skin ? rng.uniform(180, 240) : rng.uniform(0, 120);
    t.bgr.emplace_back(static_cast<uint8_t>(b), static_cast<uint8_t>(g), static_cast<uint8_t>(r));
    t.skin.push_back(skin ? 1 : 0);
  }
  in.pixel_tables.push_back(t);
  SkinTrainingOptions o;
  o.baselines = false;
  const SkinTrainingResult res = train_skin_model(in, o);
  EXPECT_EQ(res.model.training.pixel_rows, 4000);
  EXPECT_GT(res.model.training.validation_f1, 0.8);
  cv::Mat mask;
  SkinClassifier c(res.model);
  c.classify(cv::Mat(2, 2, CV_8UC3, cv::Scalar(110, 140, 210)), mask);
  EXPECT_EQ(cv::countNonZero(mask), 4);
  c.classify(cv::Mat(2, 2, CV_8UC3, cv::Scalar(200, 50, 30)), mask);
  EXPECT_EQ(cv::countNonZero(mask), 0);

  // Rects: a skin and a non-skin rectangle of one photo; outside the photo is an error.
  TempDir dir("train_rects");
  cv::Mat img(20, 40, CV_8UC3, cv::Scalar(200, 60, 40));
  img(cv::Rect(0, 0, 20, 20)).setTo(cv::Scalar(110, 140, 210));
  save_image(dir / "r.png", img);
  std::ofstream(dir / "rects.txt") << "r.png 0 0 20 20 skin\nr.png 20 0 20 20 nonskin\n";
  SkinTrainingInput rin;
  rin.rects = read_skin_rects(dir / "rects.txt");
  const SkinTrainingResult rres = train_skin_model(rin, o);
  EXPECT_EQ(rres.model.training.rects, 2);
  // 400 pixels as they are, plus every 2nd pixel in x and y (100) under each of the 16 changes of
  // the default augmentation.
  EXPECT_EQ(rres.model.training.skin_pixels, 400 + 16 * 100);
  o.augmentation = {};
  EXPECT_EQ(train_skin_model(rin, o).model.training.skin_pixels, 400);
  std::ofstream(dir / "rects.txt") << "r.png 30 0 20 20 skin\n";
  rin.rects = read_skin_rects(dir / "rects.txt");
  EXPECT_MESSAGE_HAS([&] { train_skin_model(rin, o); }, "is outside the 40x20");
}

TEST(SkinAugmentation, TablesFollowTheirDefinition) {
  SkinPhotometricChange id;
  for (int c = 0; c < 3; ++c) {
    const std::array<uint8_t, 256> t = photometric_table(id, c);
    for (int v = 0; v < 256; ++v) EXPECT_EQ(t[static_cast<size_t>(v)], v) << "identity at " << v;
  }
  SkinPhotometricChange dim;
  dim.exposure = 0.5;
  dim.white_balance_bgr = {1, 1, 1.5};
  const std::array<uint8_t, 256> b = photometric_table(dim, 0), r = photometric_table(dim, 2);
  // 255 (0.5)^(1/2.2) = 186.0; red: 0.75 -> 255 * 0.75^(1/2.2) = 224.3.
  EXPECT_EQ(b[255], 186);
  EXPECT_EQ(r[255], 224);
  EXPECT_EQ(b[0], 0);
  for (int v = 1; v < 256; ++v) {
    EXPECT_GE(b[static_cast<size_t>(v)], b[static_cast<size_t>(v - 1)]) << "monotone at " << v;
    EXPECT_GE(r[static_cast<size_t>(v)], b[static_cast<size_t>(v)]);
  }
  SkinPhotometricChange g;
  g.gamma = 1.25;  // darker mid-tones, same ends
  const std::array<uint8_t, 256> tg = photometric_table(g, 1);
  EXPECT_EQ(tg[0], 0);
  EXPECT_EQ(tg[255], 255);
  EXPECT_LT(tg[128], 128);
  // The image version applies the same tables.
  const cv::Mat img = random_bgr(7, 9, 3);
  const cv::Mat out = apply_photometric_change(img, dim);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b& a = img.at<cv::Vec3b>(y, x);
      const cv::Vec3b& o = out.at<cv::Vec3b>(y, x);
      EXPECT_EQ(o[0], b[a[0]]);
      EXPECT_EQ(o[2], r[a[2]]);
    }
}

TEST(SkinAugmentation, CountsEveryStridethPixelUnderEveryChangeDeterministically) {
  const cv::Mat img = random_bgr(10, 12, 5);
  cv::Mat skin(img.size(), CV_8UC1, cv::Scalar(0));
  skin(cv::Rect(0, 0, 6, 10)).setTo(255);
  const SkinAugmentation aug = default_skin_augmentation();
  EXPECT_EQ(aug.changes.size(), 16u);
  EXPECT_EQ(aug.stride, 2);
  SkinHistogram plain(SkinColorSpace::kRgb, {8, 8, 8});
  SkinHistogram a(SkinColorSpace::kRgb, {8, 8, 8}, aug), b(SkinColorSpace::kRgb, {8, 8, 8}, aug);
  plain.add_photo(img, skin, false);
  a.add_photo(img, skin, false);
  b.add_photo(img, skin, false);
  EXPECT_EQ(plain.skin_total(), 60);
  EXPECT_EQ(plain.nonskin_total(), 60);
  EXPECT_EQ(a.skin_total(), 60 + 16 * 15);  // 6x10 skin pixels, 3x5 of them on each grid
  EXPECT_EQ(a.nonskin_total(), 60 + 16 * 15);
  EXPECT_EQ(a.skin(), b.skin());
  EXPECT_EQ(a.nonskin(), b.nonskin());
  // A single dim change moves counts into darker RGB buckets.
  SkinAugmentation one;
  one.changes.resize(1);
  one.changes[0].exposure = 0.1;
  one.stride = 1;
  SkinHistogram d(SkinColorSpace::kRgb, {8, 8, 8}, one);
  const cv::Mat bright(4, 4, CV_8UC3, cv::Scalar(200, 200, 200));
  d.add_photo(bright, cv::Mat(4, 4, CV_8UC1, cv::Scalar(255)), false);
  // 200 -> 255 (0.1 (200/255)^2.2)^(1/2.2) = 200 * 0.1^(1/2.2) = 70.4 -> bucket 70 * 8 / 256 = 2.
  const int lit = (6 * 8 + 6) * 8 + 6, dim = (2 * 8 + 2) * 8 + 2;
  EXPECT_EQ(d.skin()[static_cast<size_t>(lit)], 16);
  EXPECT_EQ(d.skin()[static_cast<size_t>(dim)], 16);
  EXPECT_EQ(describe(SkinAugmentation{}), "none");
  EXPECT_NE(describe(aug).find("16 photometric changes"), std::string::npos) << describe(aug);
}

TEST(SkinTraining, TargetFprThresholdKeepsTheHeldOutFprWithinTheTarget) {
  TempDir dir("train_fpr");
  make_photo_set(dir, 10);
  // Blur the classes into each other so that the target matters.
  for (int i = 0; i < 10; ++i) {
    cv::Mat img = load_image(dir / "images" / name_of(i, ".png"), ImageMode::kColor);
    cv::RNG rng(static_cast<uint64_t>(30 + i));
    cv::Mat noise(img.size(), CV_8UC3);
    rng.fill(noise, cv::RNG::NORMAL, cv::Scalar(0, 0, 0), cv::Scalar(40, 40, 40));
    cv::Mat noisy;
    cv::add(img, noise, noisy);
    save_image(dir / "images" / name_of(i, ".png"), noisy);
  }
  SkinTrainingOptions o;
  o.test_share = 0;
  o.baselines = false;
  o.augmentation = {};
  o.threshold_rule = SkinThresholdRule::kTargetFpr;
  double last_threshold = 1e9;
  for (const double target : {0.001, 0.01, 0.05}) {
    o.target_fpr = target;
    const SkinTrainingResult r = train_skin_model(input_of(dir), o);
    EXPECT_LE(r.model.training.validation_fpr, target) << target;
    EXPECT_GT(r.model.training.validation_tpr, 0) << target;
    EXPECT_LE(r.model.threshold, last_threshold) << "a looser target, a lower threshold";
    last_threshold = r.model.threshold;
    EXPECT_EQ(r.model.training.threshold_rule.rfind("target-fpr", 0), 0u)
        << r.model.training.threshold_rule;
  }
  EXPECT_EQ(parse_skin_threshold_rule("target-fpr"), SkinThresholdRule::kTargetFpr);
  EXPECT_EQ(parse_skin_threshold_rule("pooled"), SkinThresholdRule::kPooledBestF1);
  EXPECT_MESSAGE_HAS([] { parse_skin_threshold_rule("best"); }, "threshold rule = 'best'");
}

TEST(SkinTraining, OptionsAreValidated) {
  SkinTrainingOptions o;
  o.validation_share = 0.6;
  o.test_share = 0.5;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "validation_share + test_share = 1.1");
  o = {};
  o.bins = {0, 16, 16};
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "bins[0] = 0");
  o = {};
  o.threshold_folds = 1;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "threshold_folds = 1");
  o = {};
  o.pseudo_count = 0;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "pseudo_count = 0");
  o = {};
  o.target_fpr = 1.5;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "target_fpr = 1.5");
  o = {};
  o.augmentation.stride = 0;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "augmentation.stride = 0");
  o = {};
  o.augmentation.changes[3].exposure = 0;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "augmentation.changes[3]: exposure = 0");
  o = {};
  o.augmentation.changes[0].white_balance_bgr[2] = 9;
  EXPECT_MESSAGE_HAS([&] { o.validate(); }, "white_balance_bgr[2] = 9");
}

TEST(SkinTraining, ShippedModelLoadsAndDescribesItself) {
  const SkinModel m = read_skin_model(fs::path(HEADLOC_SOURCE_DIR) / "models" / "skin_default.yml");
  EXPECT_EQ(m.color_space, SkinColorSpace::kNormalizedRgb);
  EXPECT_EQ(m.decision, SkinDecision::kLikelihoodRatio);
  EXPECT_FALSE(m.rule_gate);  // format 2: augmentation instead of the rule gate (docs/skin.md)
  EXPECT_EQ(m.training.augmentation, describe(default_skin_augmentation()));
  EXPECT_EQ(m.training.threshold_rule, "target-fpr 0.150");
  EXPECT_EQ(m.training.photos, 60);
  EXPECT_NE(m.training.command.find("headloc-train-skin"), std::string::npos);
}

}  // namespace
}  // namespace headloc
