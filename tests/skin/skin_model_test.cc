// The model file: read-back, validation, malformed, foreign and newer files; bucket scores.
#include <cmath>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/skin/skin_model.h"
#include "test_util.h"

namespace headloc {
namespace {

using skin_test::message;
using skin_test::random_model;
using skin_test::TempDir;
namespace fs = std::filesystem;

constexpr double kCountTol = 0;  // counts are stored exactly

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_text(const fs::path& p, const std::string& s) { std::ofstream(p) << s; }

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const size_t i = s.find(from);
  EXPECT_NE(i, std::string::npos) << "test setup: '" << from << "' not in the file";
  if (i != std::string::npos) s.replace(i, from.size(), to);
  return s;
}

void expect_same(const SkinModel& a, const SkinModel& b) {
  EXPECT_EQ(a.color_space, b.color_space);
  EXPECT_EQ(a.bins, b.bins);
  EXPECT_EQ(a.decision, b.decision);
  EXPECT_EQ(a.threshold, b.threshold);
  EXPECT_EQ(a.smoothing_sigma, b.smoothing_sigma);
  EXPECT_EQ(a.pseudo_count, b.pseudo_count);
  EXPECT_EQ(a.gray_world, b.gray_world);
  EXPECT_EQ(a.rule_gate, b.rule_gate);
  ASSERT_EQ(a.skin_counts.size(), b.skin_counts.size());
  for (size_t i = 0; i < a.skin_counts.size(); ++i) {
    EXPECT_NEAR(a.skin_counts[i], b.skin_counts[i], kCountTol) << "bucket " << i;
    EXPECT_NEAR(a.nonskin_counts[i], b.nonskin_counts[i], kCountTol) << "bucket " << i;
  }
  EXPECT_EQ(a.training.created, b.training.created);
  EXPECT_EQ(a.training.command, b.training.command);
  EXPECT_EQ(a.training.photos, b.training.photos);
  EXPECT_EQ(a.training.validation_photos, b.training.validation_photos);
  EXPECT_EQ(a.training.skipped_photos, b.training.skipped_photos);
  EXPECT_EQ(a.training.rects, b.training.rects);
  EXPECT_EQ(a.training.augmentation, b.training.augmentation);
  EXPECT_EQ(a.training.threshold_rule, b.training.threshold_rule);
  EXPECT_EQ(a.training.pixel_rows, b.training.pixel_rows);
  EXPECT_EQ(a.training.skin_pixels, b.training.skin_pixels);
  EXPECT_EQ(a.training.nonskin_pixels, b.training.nonskin_pixels);
  EXPECT_EQ(a.training.validation_f1, b.training.validation_f1);
  EXPECT_EQ(a.training.validation_tpr, b.training.validation_tpr);
  EXPECT_EQ(a.training.validation_fpr, b.training.validation_fpr);
  EXPECT_EQ(a.training.validation_precision, b.training.validation_precision);
}

TEST(SkinModelFile, ReadBackIsExact) {
  TempDir dir("model_rt");
  SkinModel m = random_model(7, {5, 6, 7});
  m.color_space = SkinColorSpace::kYCrCb;
  m.threshold = -0.123456789012345;
  m.smoothing_sigma = 0.75;
  m.gray_world = true;
  m.rule_gate = true;
  m.training.photos = 12;
  m.training.validation_photos = 4;
  m.training.skipped_photos = 1;
  m.training.rects = 3;
  m.training.pixel_rows = 168099;
  m.training.skin_pixels = 1234;
  m.training.nonskin_pixels = 5678;
  m.training.validation_f1 = 0.6543210987654321;
  m.training.validation_tpr = 0.7;
  m.training.validation_fpr = 0.1;
  m.training.validation_precision = 0.6;
  m.training.command = "headloc-train-skin --images 'a b' --out x.yml";
  m.training.augmentation = "16 photometric changes (linear exposure 0.1..1.8), stride 2";
  m.training.threshold_rule = "target-fpr 0.100";
  write_skin_model(m, dir / "m.yml");
  expect_same(m, read_skin_model(dir / "m.yml"));
  // Fractional counts (weighted samples) are stored as doubles and read back exactly too.
  m.skin_counts[3] = 0.1;
  m.nonskin_counts[5] = 1e12;
  write_skin_model(m, dir / "f.yml");
  expect_same(m, read_skin_model(dir / "f.yml"));
}

TEST(SkinModelFile, EveryEnumReadsBack) {
  TempDir dir("model_enums");
  for (SkinColorSpace s : {SkinColorSpace::kNormalizedRgb, SkinColorSpace::kNormalizedRgIntensity,
                           SkinColorSpace::kYCrCb, SkinColorSpace::kRgb})
    for (SkinDecision d : {SkinDecision::kNonEmptyBucket, SkinDecision::kLikelihoodRatio}) {
      SkinModel m = random_model(3);
      m.color_space = s;
      m.decision = d;
      write_skin_model(m, dir / "m.yml");
      expect_same(m, read_skin_model(dir / "m.yml"));
      EXPECT_EQ(parse_skin_color_space(to_string(s)), s);
      EXPECT_EQ(parse_skin_decision(to_string(d)), d);
    }
  EXPECT_MESSAGE_HAS([] { parse_skin_color_space("hsv"); }, "color space = 'hsv'");
  EXPECT_MESSAGE_HAS([] { parse_skin_decision("maybe"); }, "non-empty-bucket or likelihood-ratio");
}

TEST(SkinModelFile, WriteIsAtomicAndChecked) {
  TempDir dir("model_atomic");
  SkinModel m = random_model(1);
  write_skin_model(m, dir / "m.yml");
  const std::string before = read_text(dir / "m.yml");
  SkinModel bad = m;
  bad.bins = {1, 8, 8};
  EXPECT_MESSAGE_HAS([&] { write_skin_model(bad, dir / "m.yml"); }, "bins[0] = 1");
  EXPECT_EQ(read_text(dir / "m.yml"), before) << "a failed write must leave the old file";
  EXPECT_MESSAGE_HAS([&] { write_skin_model(m, dir / "no" / "such" / "m.yml"); }, "does not exist");
  for (const auto& e : fs::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename(), "m.yml") << "temporary left behind: " << e.path();
}

TEST(SkinModelFile, MissingCorruptForeignAndNewerFilesNameTheFile) {
  TempDir dir("model_bad");
  const fs::path p = dir / "m.yml";
  EXPECT_MESSAGE_HAS([&] { read_skin_model(dir / "none.yml"); }, "none.yml: no such file");
  write_text(p, "\x01\x02 this is { not yaml ]]\n");
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, p.string());
  write_text(p, "");
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, p.string());
  // A foreign but valid YAML file (a rig file, say).
  write_text(p, "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n");
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, "not a headloc skin model");
  write_skin_model(random_model(2), p);
  const std::string good = read_text(p);
  write_text(p, replace(good, "version: 2", "version: 3"));
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, "version 3 is newer than this program reads (2)");
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, p.string());
  write_text(p, replace(good, "version: 2", "version: 0"));
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, "version = 0");
}

// Format 1 (before the augmentation and threshold rule were recorded) is still read: the two
// training keys are then empty, everything else as written.
TEST(SkinModelFile, FormatOneFilesAreRead) {
  TempDir dir("model_v1");
  SkinModel m = random_model(9, {4, 5, 6});
  m.training.augmentation = "none";
  m.training.threshold_rule = "median-of-folds";
  write_skin_model(m, dir / "m.yml");
  std::string v1 = replace(read_text(dir / "m.yml"), "version: 2", "version: 1");
  for (const std::string key : {"   augmentation: ", "   threshold_rule: "}) {
    const size_t at = v1.find(key);
    ASSERT_NE(at, std::string::npos) << key;
    v1.erase(at, v1.find('\n', at) + 1 - at);
  }
  write_text(dir / "v1.yml", v1);
  const SkinModel back = read_skin_model(dir / "v1.yml");
  EXPECT_EQ(back.training.augmentation, "");
  EXPECT_EQ(back.training.threshold_rule, "");
  m.training.augmentation.clear();
  m.training.threshold_rule.clear();
  expect_same(m, back);
  // The same file claiming format 2 lacks the keys format 2 requires.
  write_text(dir / "v2.yml", replace(v1, "version: 1", "version: 2"));
  EXPECT_MESSAGE_HAS([&] { read_skin_model(dir / "v2.yml"); }, "missing key 'augmentation'");
}

TEST(SkinModelFile, MalformedFieldsAreRejectedWithTheField) {
  TempDir dir("model_malformed");
  const fs::path p = dir / "m.yml";
  SkinModel m = random_model(5, {4, 4, 4});
  write_skin_model(m, p);
  const std::string good = read_text(p);
  struct Case {
    std::string from, to, expected;
  };
  const std::vector<Case> cases = {
      {"color_space: normalized-rgb", "color_space: lab", "color space = 'lab'"},
      {"decision: likelihood-ratio", "decision: 7", "key 'decision' must be a string"},
      {"   - 4\n   - 4\n   - 4\n", "   - 4\n   - 4\n", "'bins' must be a list of 3"},
      {"   - 4\n   - 4\n   - 4\n", "   - 4\n   - 4\n   - 999\n", "bins[2] = 999"},
      {"threshold: ", "thresh: ", "missing key 'threshold'"},
      {"pseudo_count: ", "pseudo_count: -3\nx: ", "pseudo_count"},
      {"gray_world: 0", "gray_world: maybe", "key 'gray_world' must be an integer"},
      {"training:", "trainin:", "missing map 'training'"},
      {"   augmentation: ", "   augmentatio: ", "missing key 'augmentation'"},
      {"   threshold_rule: ", "   threshold_rul: ", "missing key 'threshold_rule'"},
      {"nonempty_buckets: ", "nonempty_buckets: 1000\nx: ", "nonempty_buckets = 1000"},
      {"buckets: !!opencv-matrix", "buckets: 5\nold: !!opencv-matrix",
       "key 'buckets' is not a matrix"},
  };
  for (const Case& c : cases) {
    write_text(p, replace(good, c.from, c.to));
    const std::string msg = message([&] { read_skin_model(p); });
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "case '" << c.to << "': " << msg;
    EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
  }
  // A bucket index out of range, a duplicate and a negative count (edit the data row).
  const size_t data = good.find("data: [ ");
  ASSERT_NE(data, std::string::npos);
  const size_t first_end = good.find(',', data);
  std::string out_of_range = good;
  out_of_range.replace(data + 8, first_end - data - 8, "64");
  write_text(p, out_of_range);
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, "index 64 outside 0..63");
  std::string negative = good;
  const size_t second_end = good.find(',', first_end + 1);
  negative.replace(first_end + 1, second_end - first_end - 1, " -5");
  write_text(p, negative);
  EXPECT_MESSAGE_HAS([&] { read_skin_model(p); }, "negative or non-finite count");
}

TEST(SkinModel, ValidateNamesTheProblem) {
  SkinModel m = random_model(1);
  EXPECT_NO_THROW(m.validate());
  SkinModel a = m;
  a.skin_counts.pop_back();
  EXPECT_MESSAGE_HAS([&] { a.validate(); }, "expected 512");
  SkinModel b = m;
  std::fill(b.nonskin_counts.begin(), b.nonskin_counts.end(), 0.0);
  EXPECT_MESSAGE_HAS([&] { b.validate(); }, "needs non-skin counts");
  b.decision = SkinDecision::kNonEmptyBucket;
  EXPECT_NO_THROW(b.validate());
  SkinModel c = m;
  c.threshold = std::nan("");
  EXPECT_MESSAGE_HAS([&] { c.validate(); }, "threshold = nan");
  SkinModel d = m;
  std::fill(d.skin_counts.begin(), d.skin_counts.end(), 0.0);
  EXPECT_MESSAGE_HAS([&] { d.validate(); }, "no skin sample");
}

TEST(SkinModel, ColourCoordinatesFollowTheirDefinitions) {
  constexpr double kTol = 1e-12;
  // eq. 8: the unit vector of (R, G, B).
  const auto n = skin_color_coords(SkinColorSpace::kNormalizedRgb, 4, 0, 3);  // B=4 G=0 R=3
  EXPECT_NEAR(n[0], 0.6, kTol);
  EXPECT_NEAR(n[1], 0.0, kTol);
  EXPECT_NEAR(n[2], 0.8, kTol);
  const auto black = skin_color_coords(SkinColorSpace::kNormalizedRgb, 0, 0, 0);
  EXPECT_EQ(black[0] + black[1] + black[2], 0.0);
  const auto ri = skin_color_coords(SkinColorSpace::kNormalizedRgIntensity, 51, 102, 102);
  EXPECT_NEAR(ri[0], 0.4, kTol);
  EXPECT_NEAR(ri[1], 0.4, kTol);
  EXPECT_NEAR(ri[2], 255.0 / 765, kTol);
  const auto y = skin_color_coords(SkinColorSpace::kYCrCb, 255, 255, 255);
  EXPECT_NEAR(y[0], 1.0, kTol);
  EXPECT_NEAR(y[1], 128.0 / 255, kTol);
  EXPECT_NEAR(y[2], 128.0 / 255, kTol);
}

TEST(SkinModel, ScoresAreTheLogLikelihoodRatio) {
  SkinModel m = random_model(11, {4, 4, 4});
  m.pseudo_count = 1;
  const std::vector<float> s = skin_bucket_scores(m);
  double st = 0, nt = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    st += m.skin_counts[i];
    nt += m.nonskin_counts[i];
  }
  constexpr double kScoreTol = 1e-5;
  const double n = static_cast<double>(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    const double expected = std::log((m.skin_counts[i] + 1) / (st + n)) -
                            std::log((m.nonskin_counts[i] + 1) / (nt + n));
    EXPECT_NEAR(s[i], expected, kScoreTol) << "bucket " << i;
  }
  // Smoothing keeps scores finite and changes them; the non-empty rule gives +-1.
  m.smoothing_sigma = 1;
  const std::vector<float> sm = skin_bucket_scores(m);
  bool changed = false;
  for (size_t i = 0; i < s.size(); ++i) {
    EXPECT_TRUE(std::isfinite(sm[i]));
    changed |= static_cast<double>(std::abs(sm[i] - s[i])) > kScoreTol;
  }
  EXPECT_TRUE(changed);
  m.decision = SkinDecision::kNonEmptyBucket;
  const std::vector<float> ne = skin_bucket_scores(m);
  for (size_t i = 0; i < ne.size(); ++i) EXPECT_EQ(ne[i], m.skin_counts[i] > 0 ? 1.0f : -1.0f);
}

TEST(SkinModel, LutScoresAtEightBitsAreTheBucketScoresOfEachColour) {
  const SkinModel m = random_model(13);
  const std::vector<float> buckets = skin_bucket_scores(m);
  const std::vector<float> lut = skin_lut_scores(m, 8);
  std::mt19937_64 rng(3);
  for (int k = 0; k < 20000; ++k) {
    const uint32_t c = static_cast<uint32_t>(rng() & 0xFFFFFF);
    const uint8_t b = static_cast<uint8_t>(c >> 16), g = static_cast<uint8_t>(c >> 8),
                  r = static_cast<uint8_t>(c);
    ASSERT_EQ(lut[c], buckets[static_cast<size_t>(skin_bucket_index(m, b, g, r))])
        << "BGR " << int{b} << " " << int{g} << " " << int{r};
  }
  EXPECT_MESSAGE_HAS([&] { skin_lut_scores(m, 4); }, "lut_bits = 4");
}

}  // namespace
}  // namespace headloc
