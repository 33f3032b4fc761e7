#include "headloc/head/head_verifier.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

const std::filesystem::path kShippedFile =
    std::filesystem::path(HEADLOC_SOURCE_DIR) / "models/head_verifier.yml";

std::filesystem::path temp_path(const std::string& name) {
  static const std::filesystem::path dir = test::process_temp_dir("headloc_verifier_test");
  return dir / name;
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// The FileError message of parsing text, "" if it parsed.
std::string parse_error(const std::string& text) {
  try {
    parse_head_verifier(text, "bad.yml");
  } catch (const FileError& e) {
    return e.what();
  }
  return "";
}

std::string replaced(std::string s, const std::string& from, const std::string& to) {
  const size_t at = s.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) s.replace(at, from.size(), to);
  return s;
}

// A head-like candidate (features of a real head) and a poster-like one, with noise.
HeadDetection candidate(bool head, std::mt19937& rng, cv::Rect box) {
  std::normal_distribution<double> n(0, 1);
  HeadDetection d;
  d.box = box;
  d.center_left = {0, 0, 2.5 + 0.2 * n(rng)};
  d.correlation = (head ? 0.75 : 0.6) + 0.08 * n(rng);
  d.skin_share = (head ? 0.3 : 0.2) + 0.08 * n(rng);
  d.relief_m = (head ? 0.06 : 0.0) + 0.02 * n(rng);
  d.relief_t = d.relief_m / 0.01;
  d.relief_block_m = d.relief_m + 0.01 * n(rng);
  d.relief_block_t = d.relief_block_m / 0.015;
  d.relief_fitted = true;
  d.relief_photometric = true;
  d.width_ratio = (head ? 1.0 : 1.3) + 0.1 * n(rng);
  d.side_fill = (head ? 0.1 : 0.5) + 0.1 * n(rng);
  d.above_fill = 0.05;
  d.below_fill = head ? 0.9 : 0.5;
  d.level_share = 0;
  d.height_m = 1.6 + 0.1 * n(rng);
  d.depth_spread_m = 0.08;
  d.measured_fill = 0.8;
  return d;
}

// Frames of one head (truth 0) and several non-heads each, boxes apart.
std::vector<VerifierFrame> frames(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<VerifierFrame> out;
  for (int f = 0; f < n; ++f) {
    VerifierFrame fr;
    fr.required = {0};
    for (int k = 0; k < 6; ++k) {
      VerifierCandidate c;
      c.head = candidate(k == 2, rng, cv::Rect(60 * k, 100, 40, 50));
      c.truth = k == 2 ? 0 : -1;
      fr.candidates.push_back(c);
    }
    out.push_back(fr);
  }
  return out;
}

// The shipped model as a format 2 model (a format 1 one padded with the shape features at weight
// 0: the same probabilities) and as a format 1 one (the first 21 features, without the trees),
// both with its single threshold and no depth bands.
HeadVerifier format2_model() {
  HeadVerifier m = *shipped_head_verifier();
  m.band_upper_depth_m.clear();  // one threshold (the shipped model's bands are format 3)
  m.band_thresholds.clear();
  const size_t n = head_verifier_feature_names().size();
  m.mean.resize(n, 0.0);
  m.scale.resize(n, 1.0);
  m.weights.resize(n, 0.0);
  return m;
}
HeadVerifier format1_model() {
  HeadVerifier m = *shipped_head_verifier();
  m.band_upper_depth_m.clear();
  m.band_thresholds.clear();
  m.mean.resize(HeadVerifier::kFormat1Features);
  m.scale.resize(HeadVerifier::kFormat1Features);
  m.weights.resize(HeadVerifier::kFormat1Features);
  m.trees.clear();
  return m;
}

TEST(HeadVerifier, FeaturesAreTheScalarsThenTheShapeGrid) {
  const std::vector<std::string>& names = head_verifier_feature_names();
  ASSERT_EQ(names.size(), HeadVerifier::kFormat1Features + 2 * kShapeCells);
  EXPECT_EQ(names[HeadVerifier::kFormat1Features - 1], "depth_m");
  EXPECT_EQ(names[HeadVerifier::kFormat1Features], "shape_dz_r0c0");
  EXPECT_EQ(names.back(), "shape_measured_r" + std::to_string(kShapeRows - 1) + "c" +
                              std::to_string(kShapeCols - 1));
  std::mt19937 rng(5);
  HeadDetection d = candidate(true, rng, {0, 0, 10, 10});
  d.shape_dz[7] = 0.25f;
  d.shape_measured[7] = 0.5f;
  d.shape_dz[8] = 0.0f;  // no measured sample in cell 8
  d.shape_measured[8] = 0.0f;
  const std::vector<double> f = head_verifier_features(d);
  ASSERT_EQ(f.size(), names.size());
  const size_t dz = HeadVerifier::kFormat1Features, share = dz + kShapeCells;
  EXPECT_EQ(f[dz + 7], 0.25);
  EXPECT_EQ(f[share + 7], 0.5);
  EXPECT_EQ(f[dz + 8], 2.0);  // the "no measured sample" code, beyond the clamped -1..1
  EXPECT_EQ(f[share + 8], 0.0);
}

// The bound over the photometric fit's outcomes is never below the probability of any outcome
// (relief_cm, relief_t and photometric anywhere in their clamped ranges, the rest fixed), on the
// shipped model with its trees, and it is reached where the model allows it.
TEST(HeadVerifier, PhotometricBoundHoldsForEveryFitOutcome) {
  const std::vector<std::string>& names = head_verifier_feature_names();
  ASSERT_EQ(names[3], "relief_cm");
  ASSERT_EQ(names[4], "relief_t");
  ASSERT_EQ(names[8], "photometric");
  ASSERT_EQ(names[14], "level_share");
  const HeadVerifier& model = *shipped_head_verifier();
  std::mt19937 rng(11);
  int below_threshold = 0;
  for (int k = 0; k < 60; ++k) {
    HeadDetection c = candidate(k % 3 == 0, rng, {0, 0, 9, 9});
    if (k % 3 == 1) {  // a wall patch: too wide, in a surface, at knee height
      c.width_ratio = 2.5;
      c.side_fill = 0.9;
      c.correlation = 0.3;
      c.height_m = 0.4;
    }
    const std::vector<double> f = head_verifier_features(c);
    const double bound = model.max_probability_over_photometric(f);
    if (bound < model.threshold) ++below_threshold;
    double best = 0;
    std::vector<double> g = f;
    for (double cm = -50; cm <= 50; cm += 2.5)
      for (double t = -10; t <= 40; t += 1.25)
        for (const double photometric : {0.0, 1.0}) {
          g[3] = cm;
          g[4] = t;
          g[8] = photometric;
          best = std::max(best, model.probability(g));
        }
    EXPECT_LE(best, bound) << "candidate " << k;
    // The looser bound with the level share and the shape cells free too.
    const double deferred = model.max_probability_over_deferred(f);
    EXPECT_LE(bound, deferred) << "candidate " << k;
    std::mt19937 pick(static_cast<unsigned>(k));
    std::uniform_real_distribution<double> u(0, 1);
    for (int trial = 0; trial < 300; ++trial) {
      g = f;
      g[3] = -50 + 100 * u(pick);
      g[4] = -10 + 50 * u(pick);
      g[8] = u(pick) < 0.5 ? 0.0 : 1.0;
      g[14] = u(pick);
      for (size_t cell = 0; cell < static_cast<size_t>(kShapeCells); ++cell) {
        g[HeadVerifier::kFormat1Features + cell] = u(pick) < 0.2 ? 2.0 : -1 + 2 * u(pick);
        g[HeadVerifier::kFormat1Features + kShapeCells + cell] = u(pick);
      }
      EXPECT_LE(model.probability(g), deferred) << "candidate " << k << ", trial " << trial;
    }
    EXPECT_LE(model.probability(f), bound) << "candidate " << k;
  }
  EXPECT_GT(below_threshold, 0);  // some candidates are hopeless whatever the fit says
  // A model of one tree splitting on relief_t at 5 (and nothing else): the bound is its best
  // leaf, and with the split on a feature the fit does not set, only that feature's branch.
  HeadVerifier m = format2_model();
  std::fill(m.weights.begin(), m.weights.end(), 0.0);
  m.bias = 0;
  m.platt_a = 1;
  m.platt_b = 0;
  VerifierTree t;
  t.feature = {4, -1, -1};
  t.left = {1, -1, -1};
  t.right = {2, -1, -1};
  t.threshold = {5, 0, 0};
  t.value = {0, -3, 2};
  m.trees = {t};
  std::vector<double> f(names.size(), 0.0);
  EXPECT_NEAR(m.max_probability_over_photometric(f), 1 / (1 + std::exp(-2.0)), 1e-8);
  m.platt_a = -1;  // p falls with the logit: the smallest leaf bounds it
  EXPECT_NEAR(m.max_probability_over_photometric(f), 1 / (1 + std::exp(-3.0)), 1e-8);
  m.platt_a = 1;
  m.trees[0].feature[0] = 0;  // correlation: fixed at 0 <= 5, so the left leaf
  EXPECT_NEAR(m.max_probability_over_photometric(f), 1 / (1 + std::exp(3.0)), 1e-8);
}

// Format 1 files (the 21 features of the models before the shape grid) are still read and give
// the same probabilities as the same model padded to format 2 with zero weights.
TEST(HeadVerifier, Format1FilesAreStillRead) {
  const HeadVerifier one = format1_model();
  const std::string text = head_verifier_yaml(one);
  EXPECT_NE(text.find("format_version: 1\n"), std::string::npos);
  EXPECT_EQ(text.find("shape_dz"), std::string::npos);
  const HeadVerifier r = parse_head_verifier(text, "one.yml");
  EXPECT_EQ(r.weights, one.weights);
  EXPECT_EQ(head_verifier_yaml(r), text);
  HeadVerifier padded = one;
  padded.mean.resize(head_verifier_feature_names().size(), 0.0);
  padded.scale.resize(head_verifier_feature_names().size(), 1.0);
  padded.weights.resize(head_verifier_feature_names().size(), 0.0);
  const std::string text2 = head_verifier_yaml(padded);
  EXPECT_NE(text2.find("format_version: 2\n"), std::string::npos);
  const HeadVerifier r2 = parse_head_verifier(text2, "two.yml");
  std::mt19937 rng(9);
  for (int k = 0; k < 20; ++k) {
    HeadDetection d = candidate(k % 2 == 0, rng, {0, 0, 10, 10});
    d.shape_dz.fill(0.3f);
    d.shape_measured.fill(0.9f);
    EXPECT_DOUBLE_EQ(r.probability(d), r2.probability(d));
  }
}

TEST(HeadVerifier, ShippedModelIsBuiltInAndIsTheLocatorsDefault) {
  const std::shared_ptr<const HeadVerifier> shipped = shipped_head_verifier();
  ASSERT_NE(shipped, nullptr);
  EXPECT_NO_THROW(shipped->validate());
  // The compiled-in copy is the file in models/.
  const HeadVerifier file = read_head_verifier(kShippedFile);
  EXPECT_EQ(head_verifier_yaml(file), head_verifier_yaml(*shipped));
  EXPECT_GT(shipped->threshold, 0.0);
  EXPECT_LT(shipped->threshold, 1.0);
  EXPECT_EQ(shipped->provenance.count("command"), 1u);
  EXPECT_EQ(shipped->provenance.at("skin_model"), "models/skin_default.yml");
  const HeadLocatorOptions o;
  EXPECT_EQ(o.decision, HeadDecision::kVerifier);
  EXPECT_EQ(o.verifier, shipped);
}

TEST(HeadVerifier, WritesAndReadsBack) {
  HeadVerifier m = format2_model();
  m.weights.back() = 0.5;  // a shape feature in use
  m.trees.push_back(VerifierTree{{static_cast<int>(m.weights.size()) - 1, -1, -1},
                                 {1, -1, -1},
                                 {2, -1, -1},
                                 {0.75, 0, 0},
                                 {0, -0.25, 0.125}});
  m.threshold = 0.37;
  m.weights[3] = -1.25e-3;
  m.provenance["note"] = "round trip";
  const std::filesystem::path p = temp_path("rt.yml");
  write_head_verifier(p, m);
  const HeadVerifier r = read_head_verifier(p);
  EXPECT_EQ(r.mean, m.mean);
  EXPECT_EQ(r.scale, m.scale);
  EXPECT_EQ(r.weights, m.weights);
  EXPECT_EQ(r.bias, m.bias);
  EXPECT_EQ(r.platt_a, m.platt_a);
  EXPECT_EQ(r.platt_b, m.platt_b);
  EXPECT_EQ(r.threshold, m.threshold);
  EXPECT_EQ(r.provenance, m.provenance);
  ASSERT_EQ(r.trees.size(), m.trees.size());
  EXPECT_EQ(r.trees.back().feature, m.trees.back().feature);
  EXPECT_EQ(r.trees.back().value, m.trees.back().value);
  EXPECT_EQ(slurp(p), head_verifier_yaml(r));  // the same bytes again
  std::mt19937 rng(3);
  HeadDetection d = candidate(true, rng, {0, 0, 10, 10});
  for (const float share : {0.5f, 1.0f}) {  // both sides of the last tree's split
    d.shape_measured.fill(share);
    EXPECT_EQ(r.probability(d), m.probability(d));
  }
  d.shape_measured.fill(0.5f);
  const double p_half = r.probability(d);
  d.shape_measured.fill(1.0f);
  EXPECT_NE(r.probability(d), p_half);  // the shape features are read
  std::filesystem::remove(p);
}

TEST(HeadVerifier, MalformedFilesAreRefusedWithTheReason) {
  const std::string good = head_verifier_yaml(format2_model());
  EXPECT_EQ(parse_error(good), "");
  EXPECT_NE(parse_error(replaced(good, "format_version: 2", "format_version: 4"))
                .find("format version 4, this build reads 1 to 3"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "format_version: 2", "format_version: 0"))
                .find("format version 0"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "format_version: 2\n", "")).find("format_version"),
            std::string::npos);
  // A format 2 file called format 1, and a format 1 file called format 2: their feature lists
  // are not that format's.
  EXPECT_NE(parse_error(replaced(good, "format_version: 2", "format_version: 1")).find("format 1"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(head_verifier_yaml(format1_model()), "format_version: 1",
                                 "format_version: 2"))
                .find("format 2"),
            std::string::npos);
  // A renamed and a missing shape cell.
  EXPECT_NE(
      parse_error(replaced(good, "   - shape_dz_r2c3\n", "   - shape_dz_r3c2\n")).find("differ"),
      std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "   - shape_measured_r0c0\n", "")).find("differ"),
            std::string::npos);
  EXPECT_NE(
      parse_error(replaced(good, "headloc-head-verifier", "headloc-skin-model")).find("'format'"),
      std::string::npos);
  // A renamed, a reordered and a missing feature.
  EXPECT_NE(parse_error(replaced(good, "side_fill", "side_fill_v2")).find("differ"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "   - side_fill\n   - above_fill\n",
                                 "   - above_fill\n   - side_fill\n"))
                .find("differ"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "   - depth_m\n", "")).find("differ"), std::string::npos);
  // Truncated anywhere: refused, never a partial model.
  for (const double share : {0.1, 0.3, 0.5, 0.7, 0.9}) {
    const std::string cut = good.substr(0, static_cast<size_t>(share * good.size()));
    EXPECT_NE(parse_error(cut), "") << "cut at " << share;
  }
  // A tree whose child points back (the walk would never end) and a bad feature index.
  EXPECT_NE(parse_error(replaced(good, "left: [ 1,", "left: [ 0,")).find("tree 0"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "feature: [ ", "feature: [ 99")).find("tree 0"),
            std::string::npos);
  EXPECT_NE(parse_error(""), "");
  EXPECT_NE(parse_error("not: [yaml"), "");
  EXPECT_NE(parse_error(replaced(good, "\nthreshold: ", "\nthreshold: 7")).find("threshold"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "bias: ", "bias: [1, 2]\nbias_old: ")).find("'bias'"),
            std::string::npos);
  try {
    read_head_verifier(temp_path("missing.yml"));
    ADD_FAILURE() << "no error for a missing file";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("no such file"), std::string::npos);
  }
}

// A model with thresholds per depth band: format 3, either feature list; threshold_at picks the
// band of the candidate's depth (the lower edge belongs to the band above it).
HeadVerifier banded_model(const HeadVerifier& base) {
  HeadVerifier m = base;
  m.band_upper_depth_m = {1.5, 2.5, 3.5};
  m.band_thresholds = {0.62, 0.9, 0.95, 0.985};
  return m;
}

TEST(HeadVerifier, BandedThresholdsWriteAndReadBack) {
  for (const HeadVerifier& base : {format1_model(), format2_model()}) {
    const HeadVerifier m = banded_model(base);
    EXPECT_DOUBLE_EQ(m.threshold_at(0.9), 0.62);
    EXPECT_DOUBLE_EQ(m.threshold_at(1.5), 0.9);
    EXPECT_DOUBLE_EQ(m.threshold_at(2.49), 0.9);
    EXPECT_DOUBLE_EQ(m.threshold_at(3.0), 0.95);
    EXPECT_DOUBLE_EQ(m.threshold_at(7.0), 0.985);
    EXPECT_DOUBLE_EQ(m.threshold_at(std::numeric_limits<double>::quiet_NaN()), m.threshold);
    const std::filesystem::path p = temp_path("banded.yml");
    write_head_verifier(p, m);
    const std::string text = slurp(p);
    EXPECT_NE(text.find("format_version: 3\n"), std::string::npos);
    EXPECT_NE(text.find("band_upper_depth_m"), std::string::npos);
    const HeadVerifier r = read_head_verifier(p);
    EXPECT_EQ(r.band_upper_depth_m, m.band_upper_depth_m);
    EXPECT_EQ(r.band_thresholds, m.band_thresholds);
    EXPECT_EQ(r.threshold, m.threshold);
    EXPECT_EQ(r.weights, m.weights);
    EXPECT_EQ(r.trees.size(), m.trees.size());
    EXPECT_EQ(head_verifier_yaml(r), text);  // the same bytes again
    std::mt19937 rng(4);
    const HeadDetection d = candidate(true, rng, {0, 0, 10, 10});
    EXPECT_EQ(r.probability(d), m.probability(d));
    std::filesystem::remove(p);
  }
  // Without bands the file is the format of its feature list, as before format 3.
  EXPECT_NE(head_verifier_yaml(format1_model()).find("format_version: 1\n"), std::string::npos);
  EXPECT_EQ(head_verifier_yaml(format2_model()).find("\nband_thresholds:"), std::string::npos);
}

TEST(HeadVerifier, MalformedBandsAreRefusedWithTheReason) {
  const std::string good = head_verifier_yaml(banded_model(format1_model()));
  EXPECT_EQ(parse_error(good), "");
  // Bands in a file of an older format, a format 3 file without them.
  EXPECT_NE(parse_error(replaced(good, "format_version: 3", "format_version: 1"))
                .find("need format_version 3"),
            std::string::npos);
  std::string no_bands = good;
  const size_t a = no_bands.find("band_upper_depth_m");
  const size_t b = no_bands.find("target_false_heads_per_frame");
  ASSERT_LT(a, b);
  no_bands.erase(a, b - a);
  EXPECT_NE(parse_error(no_bands).find("'band_thresholds'"), std::string::npos);
  // One edge too many or too few, edges not ascending, a threshold outside 0..1, not numbers.
  const std::string edges = "band_upper_depth_m:\n   - 1.5";
  EXPECT_NE(parse_error(replaced(good, edges, "band_upper_depth_m:\n   - 1.\n   - 1.5"))
                .find("'band_upper_depth_m' holds 4 numbers, expected 3"),
            std::string::npos);
  std::string short_edges = good;
  const size_t e0 = short_edges.find(edges) + std::string("band_upper_depth_m:\n").size();
  short_edges.erase(e0, short_edges.find('\n', e0) + 1 - e0);
  EXPECT_NE(parse_error(short_edges).find("'band_upper_depth_m' holds 2 numbers"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, edges, "band_upper_depth_m:\n   - 2.6")).find("ascending"),
            std::string::npos);
  const std::string thresholds = "band_thresholds:\n   - 6.2";
  std::string above_one = good;  // the first threshold's whole line replaced by 1.62
  const size_t t0 = above_one.find(thresholds) + std::string("band_thresholds:\n").size();
  above_one.replace(t0, above_one.find('\n', t0) - t0, "   - 1.62");
  EXPECT_NE(parse_error(above_one).find("band_thresholds[0] = 1.62"), std::string::npos);
  EXPECT_NE(parse_error(replaced(good, thresholds, "band_thresholds:\n   - near\n   - 6.2"))
                .find("'band_thresholds'"),
            std::string::npos);
  EXPECT_NE(parse_error(replaced(good, "band_thresholds:\n", "band_thresholds: 0.5\nold:\n"))
                .find("'band_thresholds'"),
            std::string::npos);
  for (const double share : {0.93, 0.96}) {  // cut inside the bands
    EXPECT_NE(parse_error(good.substr(0, static_cast<size_t>(share * good.size()))), "");
  }
  HeadVerifier m = banded_model(format1_model());
  m.band_thresholds.pop_back();
  EXPECT_THROW(m.validate(), Error);
}

TEST(HeadVerifier, ModelsOfAnotherFeatureCountAreRefused) {
  HeadVerifier m = *shipped_head_verifier();
  m.weights.pop_back();
  EXPECT_THROW(m.validate(), Error);
  HeadVerifier z = *shipped_head_verifier();
  z.scale[0] = 0;
  EXPECT_THROW(z.validate(), Error);
  HeadLocatorOptions o;
  o.verifier = std::make_shared<const HeadVerifier>(z);
  EXPECT_THROW(o.validate(), OptionError);
  o.verifier = nullptr;
  try {
    o.validate();
    ADD_FAILURE() << "no error without a model";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("verifier"), std::string::npos);
  }
  o.decision = HeadDecision::kHandCuts;
  EXPECT_NO_THROW(o.validate());
}

TEST(HeadVerifierTraining, SeparatesHeadsMeetsTheBudgetAndIsDeterministic) {
  const std::vector<VerifierFrame> fit = frames(60, 1), val = frames(40, 2);
  VerifierTrainingOptions to;
  to.target_false_heads_per_frame = 0.05;
  VerifierTrainingSummary sum;
  const HeadVerifier m = train_head_verifier(fit, val, to, &sum);
  EXPECT_EQ(sum.positives, 60);
  EXPECT_EQ(sum.negatives, 300);
  EXPECT_LE(sum.validation.false_heads_per_frame(), 0.05);
  EXPECT_GE(sum.validation.found_share(), 0.9);  // the classes are well apart
  // Heads get a high, non-heads a low calibrated probability on fresh frames.
  const std::vector<VerifierFrame> fresh = frames(40, 3);
  double p_head = 0, p_not = 0;
  for (const VerifierFrame& f : fresh) {
    for (const VerifierCandidate& c : f.candidates) {
      (c.truth >= 0 ? p_head : p_not) += m.probability(c.head);
    }
  }
  EXPECT_GT(p_head / 40, 0.8);
  EXPECT_LT(p_not / 200, 0.1);
  HeadLocatorOptions lo;
  lo.decision = HeadDecision::kHandCuts;
  const VerifierReplay r = replay_verifier(fresh, m, m.threshold, lo);
  EXPECT_GE(r.found, 36);
  EXPECT_LE(r.false_heads, 4);
  // The same frames give the same bytes.
  EXPECT_EQ(head_verifier_yaml(train_head_verifier(fit, val, to)), head_verifier_yaml(m));
  // No head at all: refused.
  std::vector<VerifierFrame> none = fit;
  for (VerifierFrame& f : none) {
    for (VerifierCandidate& c : f.candidates) c.truth = -1;
  }
  EXPECT_THROW(train_head_verifier(none, val, to), Error);
}

// A format 1 model (the 21 scalar features) without the appearance features it is told to leave
// out: 21 weights, 0 for the excluded ones, no tree splits on them, so p does not change with
// them; written as format 1 and read back the same. A name the model does not read is refused.
TEST(HeadVerifierTraining, TrainsAFormat1ModelWithoutExcludedFeatures) {
  const std::vector<VerifierFrame> fit = frames(60, 1), val = frames(40, 2);
  VerifierTrainingOptions to;
  to.target_false_heads_per_frame = 0.05;
  to.features = HeadVerifier::kFormat1Features;
  to.excluded = {"skin_share", "relief_t"};
  const HeadVerifier m = train_head_verifier(fit, val, to);
  ASSERT_EQ(m.weights.size(), HeadVerifier::kFormat1Features);
  const std::vector<std::string>& names = head_verifier_feature_names();
  const auto index = [&](const char* name) {
    return static_cast<int>(std::find(names.begin(), names.end(), name) - names.begin());
  };
  EXPECT_EQ(m.weights[static_cast<size_t>(index("skin_share"))], 0.0);
  EXPECT_EQ(m.weights[static_cast<size_t>(index("relief_t"))], 0.0);
  EXPECT_NE(m.weights[static_cast<size_t>(index("correlation"))], 0.0);
  ASSERT_FALSE(m.trees.empty());
  for (const VerifierTree& t : m.trees) {
    for (int f : t.feature) {
      EXPECT_NE(f, index("skin_share"));
      EXPECT_NE(f, index("relief_t"));
      EXPECT_LT(f, static_cast<int>(HeadVerifier::kFormat1Features));
    }
  }
  std::mt19937 rng(7);
  HeadDetection h = candidate(true, rng, cv::Rect(0, 0, 40, 50));
  const double z = m.logit(head_verifier_features(h));
  h.skin_share = 0.0;
  h.relief_t = -5;
  EXPECT_EQ(m.logit(head_verifier_features(h)), z);
  h.correlation = 0.2;  // a feature it reads
  EXPECT_NE(m.logit(head_verifier_features(h)), z);
  EXPECT_GE(replay_verifier(val, m, m.threshold, HeadLocatorOptions{}).found_share(), 0.9);
  const std::string yaml = head_verifier_yaml(m);
  EXPECT_NE(yaml.find("format_version: 1"), std::string::npos);
  EXPECT_EQ(head_verifier_yaml(parse_head_verifier(yaml, "m.yml")), yaml);
  to.excluded = {"skin"};
  EXPECT_THROW(train_head_verifier(fit, val, to), Error);
  to.excluded = {"shape_dz_r0c0"};  // not among the 21
  EXPECT_THROW(train_head_verifier(fit, val, to), Error);
  to.excluded.clear();
  to.features = 30;
  EXPECT_THROW(train_head_verifier(fit, val, to), Error);
}

// Replay: an accepted head suppresses the candidates overlapping it at its depth, a false one
// counts, and a second detection of a found head is a false head.
// Candidates whose scalar features are all head-like, told apart by the shape grid alone: a head
// over shoulders before a far background, or a head-sized bump on a wall (everything beside it
// at its depth). The trees grown with the features sorted once are those of the reference.
TEST(HeadVerifierTraining, LearnsHeadOverShouldersFromTheShapeGrid) {
  const auto shaped = [](int n, unsigned seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<float> noise(0.0f, 0.03f);
    std::vector<VerifierFrame> out;
    for (int f = 0; f < n; ++f) {
      VerifierFrame fr;
      fr.required = {0};
      for (int k = 0; k < 4; ++k) {
        VerifierCandidate c;
        c.head = candidate(true, rng, cv::Rect(80 * k, 100, 40, 50));
        c.truth = k == 1 ? 0 : -1;
        for (int r = 0; r < kShapeRows; ++r) {
          for (int col = 0; col < kShapeCols; ++col) {
            const size_t cell = static_cast<size_t>(r) * kShapeCols + static_cast<size_t>(col);
            const bool person = col == 2 || (r >= 3 && col >= 1 && col <= 3);
            c.head.shape_dz[cell] = (c.truth == 0 && !person ? 0.8f : 0.03f) + noise(rng);
            c.head.shape_measured[cell] = 1.0f;
          }
        }
        fr.candidates.push_back(c);
      }
      out.push_back(fr);
    }
    return out;
  };
  const std::vector<VerifierFrame> fit = shaped(60, 11), val = shaped(40, 12);
  VerifierTrainingOptions to;
  to.target_false_heads_per_frame = 0.05;
  to.trees = 20;
  const HeadVerifier m = train_head_verifier(fit, val, to);
  HeadLocatorOptions lo;
  lo.decision = HeadDecision::kHandCuts;
  const VerifierReplay r = replay_verifier(shaped(40, 13), m, m.threshold, lo);
  EXPECT_GE(r.found, 36);
  EXPECT_LE(r.false_heads, 2);
  to.presort = false;
  EXPECT_EQ(head_verifier_yaml(train_head_verifier(fit, val, to)), head_verifier_yaml(m));
}

// A model whose p is sigmoid(correlation): candidates with any chosen probability.
HeadVerifier probability_of_correlation() {
  HeadVerifier m = format1_model();
  std::fill(m.mean.begin(), m.mean.end(), 0.0);
  std::fill(m.scale.begin(), m.scale.end(), 1.0);
  std::fill(m.weights.begin(), m.weights.end(), 0.0);
  m.weights[0] = 1;  // correlation
  m.bias = 0;
  m.platt_a = 1;
  m.platt_b = 0;
  m.threshold = 0.5;
  return m;
}

VerifierCandidate candidate_with(double p, double depth_m, int truth, int column) {
  VerifierCandidate c;
  c.head.correlation = std::log(p / (1 - p));
  c.head.center_left = {0, 0, depth_m};
  c.head.box = cv::Rect(80 * column, 100, 40, 50);
  c.truth = truth;
  return c;
}

// Near heads (1.2 m) the model is unsure of (p 0.6) beside far false heads it is surer of (p 0.8
// in every 10th frame): one threshold within 0.02 false heads a frame must lie above 0.8 and
// loses every near head; a band of its own for them finds them all with no false head.
std::vector<VerifierFrame> near_and_far_frames(int n, double far_false_p, int false_every) {
  std::vector<VerifierFrame> frames;
  for (int f = 0; f < n; ++f) {
    VerifierFrame fr;
    fr.required = {0, 1};
    fr.required_depth_m = {1.2, 3.0};
    fr.candidates.push_back(candidate_with(0.97, 3.0, 1, 0));
    if (f % false_every == 0) fr.candidates.push_back(candidate_with(far_false_p, 3.2, -1, 1));
    fr.candidates.push_back(candidate_with(0.6, 1.2, 0, 2));
    if (f % 10 == 5) fr.candidates.push_back(candidate_with(0.3, 1.1, -1, 3));
    frames.push_back(fr);
  }
  return frames;
}

TEST(HeadVerifierBands, AllocationSpendsTheBudgetWhereItFindsHeads) {
  const HeadVerifier m = probability_of_correlation();
  const std::vector<VerifierFrame> frames = near_and_far_frames(100, 0.8, 10);
  const HeadLocatorOptions lo;
  BandThresholdOptions o;
  o.band_upper_depth_m = {2.0};
  VerifierReplay r;
  const std::vector<double> t = allocate_band_thresholds(frames, m, o, lo, &r);
  ASSERT_EQ(t.size(), 2u);
  // The near band at the highest grid value that takes the near heads (p 0.6), the far band above
  // its false heads (0.8) and at or below its heads (0.97).
  EXPECT_GE(t[0], 0.595 - 1e-12);
  EXPECT_LE(t[0], 0.6 + 1e-12);
  EXPECT_GT(t[1], 0.8);
  EXPECT_LE(t[1], 0.97);
  EXPECT_EQ(r.found, 200);
  EXPECT_EQ(r.false_heads, 0);
  // The replay of the model with those bands says the same, per band too.
  HeadVerifier banded = m;
  banded.band_upper_depth_m = o.band_upper_depth_m;
  banded.band_thresholds = t;
  std::vector<VerifierReplay> per_band;
  const VerifierReplay rb = replay_verifier_banded(frames, banded, lo, nullptr, &per_band);
  EXPECT_EQ(rb.found, r.found);
  EXPECT_EQ(rb.false_heads, r.false_heads);
  ASSERT_EQ(per_band.size(), 2u);
  EXPECT_EQ(per_band[0].found, 100);
  EXPECT_EQ(per_band[0].required, 100);
  EXPECT_EQ(per_band[1].found, 100);
  // One threshold (no bands) within the same budget finds only the far heads.
  BandThresholdOptions one;
  one.band_upper_depth_m = {};
  VerifierReplay r1;
  const std::vector<double> t1 = allocate_band_thresholds(frames, m, one, lo, &r1);
  ASSERT_EQ(t1.size(), 1u);
  EXPECT_GT(t1[0], 0.8);
  EXPECT_EQ(r1.found, 100);
  EXPECT_EQ(replay_verifier(frames, m, t1[0], lo).found, 100);
  // A budget that pays for the far false heads (10 in 100 frames) buys the near heads with them.
  one.target_false_heads_per_frame = 0.1;
  EXPECT_EQ(replay_verifier(frames, m, allocate_band_thresholds(frames, m, one, lo)[0], lo).found,
            200);
}

TEST(HeadVerifierBands, TheCheckRaisesOnlyTheBandThatMakesFalseHeads) {
  const HeadVerifier m = probability_of_correlation();
  const HeadLocatorOptions lo;
  BandThresholdOptions o;
  o.band_upper_depth_m = {2.0};
  // Check frames where the far false heads reach p 0.9 in 5 frames of 100: over the budget.
  const std::vector<VerifierFrame> check = near_and_far_frames(100, 0.9, 20);
  VerifierReplay r;
  const std::vector<double> t = raise_band_thresholds(check, m, {0.6, 0.85}, o, lo, &r);
  ASSERT_EQ(t.size(), 2u);
  EXPECT_DOUBLE_EQ(t[0], 0.6);  // the near band made no false head
  EXPECT_GE(t[1], 0.9 - 1e-9);  // the grid value at the false heads' p 0.9 (which rounds below)
  EXPECT_LE(t[1], 0.97);        // and the far heads are kept
  EXPECT_EQ(r.false_heads, 0);
  EXPECT_EQ(r.found, 200);
  // Within the budget already: unchanged.
  EXPECT_EQ(raise_band_thresholds(check, m, t, o, lo), t);
  // Mismatched sizes and bad options are refused.
  EXPECT_THROW(raise_band_thresholds(check, m, {0.5}, o, lo), Error);
  o.band_upper_depth_m = {2.0, 1.0};
  EXPECT_THROW(allocate_band_thresholds(check, m, o, lo), OptionError);
}

TEST(HeadVerifierTraining, ReplayFollowsTheLocatorsSuppression) {
  std::mt19937 rng(5);
  VerifierFrame f;
  f.required = {0};
  VerifierCandidate a, b, c;
  a.head = candidate(true, rng, {100, 100, 40, 50});
  a.truth = 0;
  b.head = candidate(true, rng, {105, 102, 40, 50});  // overlaps a: suppressed
  b.head.center_left = a.head.center_left;
  b.truth = 0;
  c.head = candidate(true, rng, {300, 100, 40, 50});  // apart, no truth: a false head
  f.candidates = {a, b, c};
  HeadVerifier m = *shipped_head_verifier();
  HeadLocatorOptions lo;
  const VerifierReplay r = replay_verifier({f}, m, 0.0, lo);
  EXPECT_EQ(r.accepted, 2);
  EXPECT_EQ(r.found, 1);
  EXPECT_EQ(r.false_heads, 1);
  EXPECT_EQ(replay_verifier({f}, m, 1.0 + 1e-9, lo).accepted, 0);
}

}  // namespace
}  // namespace headloc
