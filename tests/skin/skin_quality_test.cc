// Quality on the repository's real photos (ECU sample, Pratheepan face and family).
//
// 1. 5-fold cross-validation by photo (every photo scored by a model that never saw it): the
//    default must beat the seed's non-empty-bucket rule by far and stay close to the rule-based
//    classifier's F1 at a much lower false-positive rate (its threshold is set for FPR 0.15 on
//    held-out photos). Measured (docs/skin.md): default F1 0.615 at FPR 0.149, rule-based 0.591
//    at FPR 0.230, the rule-gated model of format 1 0.680 at FPR 0.102.
// 2. The held-out photos of the trainer's default split under other light (exposure x0.25 in
//    linear light, a warm and a cool white balance): the default keeps its recall, the
//    rule-gated model (format 1's default) loses most of it in dim light.
#include <algorithm>

#include <gtest/gtest.h>

#include "headloc/skin/skin_training.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

constexpr double kMinF1 = 0.58;             // the default's pooled per-pixel F1 (5-fold)
constexpr double kMaxFpr = 0.17;            // its pooled FPR (the threshold targets 0.15)
constexpr double kMaxF1BelowRule = 0.0;     // at least the rule-based classifier's F1
constexpr double kMinDimRecallShare = 0.9;  // TPR under exposure x0.25 / TPR as taken
constexpr double kMaxGatedDimShare = 0.6;   // the rule-gated model's share (measured 0.53)

SkinTrainingInput repository_photos() {
  const fs::path d = fs::path(HEADLOC_SOURCE_DIR) / "data" / "skin";
  SkinTrainingInput in;
  in.pairs = pair_skin_photos({d / "ecu-sample" / "images", d / "pratheepan" / "FacePhoto",
                               d / "pratheepan" / "FamilyPhoto"},
                              {d / "ecu-sample" / "masks", d / "pratheepan" / "GroundT_FacePhoto",
                               d / "pratheepan" / "GroundT_FamilyPhoto"})
                 .pairs;
  return in;
}

TEST(SkinQuality, DefaultOnPhotosItNeverSaw) {
  const SkinTrainingInput in = repository_photos();
  ASSERT_EQ(in.pairs.size(), 60u);
  const SkinCrossValidation cv = cross_validate_skin_model(in, default_skin_training_options(), 5);
  ASSERT_EQ(cv.scores.size(), 5u);
  const SkinRates& def = cv.scores[0].pixels;
  const SkinRates& bucket = cv.scores[2].pixels;
  const SkinRates& rule = cv.scores[3].pixels;
  EXPECT_EQ(cv.scores[2].name, "seed rule (non-empty bucket)");
  EXPECT_EQ(cv.scores[3].name, "rule-based");
  // Every photo scored once: the pooled counts are all the pixels.
  EXPECT_EQ(def.tp + def.fp + def.tn + def.fn, rule.tp + rule.fp + rule.tn + rule.fn);
  EXPECT_GT(def.f1(), kMinF1);
  EXPECT_LT(def.fpr(), kMaxFpr);
  EXPECT_LT(def.fpr(), rule.fpr());
  EXPECT_GT(def.f1(), rule.f1() - kMaxF1BelowRule);
  EXPECT_GT(def.f1(), bucket.f1() + 0.2);
  std::cout << "5-fold: default F1 " << def.f1() << " FPR " << def.fpr() << ", rule-based "
            << rule.f1() << " FPR " << rule.fpr() << "\n";
}

TEST(SkinQuality, DefaultKeepsItsRecallInDimAndTintedLight) {
  const SkinTrainingInput in = repository_photos();
  SkinTrainingOptions def = default_skin_training_options(),
                      gated = rule_gated_skin_training_options();
  def.baselines = gated.baselines = false;
  const SkinTrainingResult rd = train_skin_model(in, def), rg = train_skin_model(in, gated);
  ASSERT_EQ(rd.test_photos, rg.test_photos);
  std::vector<SkinPhoto> photos;
  for (const SkinPhotoPair& p : in.pairs)
    if (std::find(rd.test_photos.begin(), rd.test_photos.end(), p.stem) != rd.test_photos.end())
      photos.push_back(load_skin_photo(p));
  ASSERT_EQ(photos.size(), 16u);
  const auto rates = [&](const SkinModel& m, const SkinPhotometricChange& ch) {
    std::vector<SkinPhoto> changed;
    changed.reserve(photos.size());
    for (const SkinPhoto& p : photos)
      changed.push_back({p.name, p.group, apply_photometric_change(p.bgr, ch), p.skin});
    std::vector<const SkinPhoto*> ptr;
    ptr.reserve(changed.size());
    for (const SkinPhoto& p : changed) ptr.push_back(&p);
    return evaluate_classifier(SkinClassifier(m), ptr);
  };
  SkinPhotometricChange as_taken, dim, warm, cool;
  dim.exposure = 0.25;
  warm.white_balance_bgr = {0.8, 1, 1.15};
  cool.white_balance_bgr = {1.2, 1, 0.85};
  const double tpr = rates(rd.model, as_taken).tpr();
  EXPECT_GT(rates(rd.model, dim).tpr(), kMinDimRecallShare * tpr);
  EXPECT_LT(rates(rg.model, dim).tpr(), kMaxGatedDimShare * rates(rg.model, as_taken).tpr());
  for (const SkinPhotometricChange& ch : {warm, cool}) {
    const SkinRates r = rates(rd.model, ch);
    EXPECT_GT(r.tpr(), 0.8 * tpr);
    EXPECT_LT(r.fpr(), 0.25);
  }
}

// models/skin_default.yml is what headloc-train-skin makes with its defaults from data/skin (the
// command in docs/skin.md: all 60 photos, --test-share 0): same settings, same counts, same
// threshold. Retrain and commit the model when the defaults or the photos change.
TEST(SkinQuality, ShippedDefaultModelIsTheTrainersDefaultOnTheRepositoryPhotos) {
  const SkinTrainingInput in = repository_photos();
  SkinTrainingOptions o = default_skin_training_options();
  o.test_share = 0;
  o.baselines = false;
  const SkinModel trained = train_skin_model(in, o).model;
  const SkinModel shipped =
      read_skin_model(fs::path(HEADLOC_SOURCE_DIR) / "models" / "skin_default.yml");
  EXPECT_EQ(shipped.color_space, trained.color_space);
  EXPECT_EQ(shipped.bins, trained.bins);
  EXPECT_EQ(shipped.decision, trained.decision);
  EXPECT_EQ(shipped.rule_gate, trained.rule_gate);
  EXPECT_EQ(shipped.gray_world, trained.gray_world);
  EXPECT_EQ(shipped.pseudo_count, trained.pseudo_count);
  EXPECT_EQ(shipped.smoothing_sigma, trained.smoothing_sigma);
  EXPECT_EQ(shipped.training.augmentation, trained.training.augmentation);
  EXPECT_EQ(shipped.training.threshold_rule, trained.training.threshold_rule);
  EXPECT_NEAR(shipped.threshold, trained.threshold, 1e-9);
  EXPECT_EQ(shipped.training.photos, 60);
  EXPECT_TRUE(shipped.skin_counts == trained.skin_counts) << "skin counts differ";
  EXPECT_TRUE(shipped.nonskin_counts == trained.nonskin_counts) << "non-skin counts differ";
}

}  // namespace
}  // namespace headloc
