#include "headloc/head/head_verifier.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <set>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/head/head_kernels.h"
#include "headloc/head/head_stages.h"

namespace headloc {

// The YAML of models/head_verifier.yml at configure time ("" when there was none).
const char* shipped_head_verifier_yaml();

namespace {

constexpr const char* kFormatName = "headloc-head-verifier";
constexpr double kNoShapeSample = 2.0;  // shape_dz of a cell without a measured sample

double finite_or(double v, double fallback = 0.0) { return std::isfinite(v) ? v : fallback; }
double clamp_t(double t) { return std::clamp(finite_or(t), -10.0, 40.0); }
double sigmoid(double z) { return 1.0 / (1.0 + std::exp(-z)); }

double read_number(const cv::FileNode& parent, const std::filesystem::path& path, const char* key) {
  const cv::FileNode node = parent[key];
  if (node.empty()) throw FileError(path, std::string("missing key '") + key + "'");
  if (!node.isReal() && !node.isInt()) {
    throw FileError(path, std::string("key '") + key + "' must be a number");
  }
  return static_cast<double>(node);
}

std::vector<double> read_numbers(const cv::FileNode& parent, const std::filesystem::path& path,
                                 const char* key, size_t n, const char* what = "one per feature") {
  const cv::FileNode node = parent[key];
  if (node.empty()) throw FileError(path, std::string("missing key '") + key + "'");
  if (!node.isSeq()) throw FileError(path, std::string("key '") + key + "' must be a list");
  std::vector<double> v;
  for (const cv::FileNode& e : node) {
    if (!e.isReal() && !e.isInt()) {
      throw FileError(path, std::string("key '") + key + "' must hold numbers only");
    }
    v.push_back(static_cast<double>(e));
  }
  if (v.size() != n) {
    throw FileError(path, std::string("key '") + key + "' holds " + std::to_string(v.size()) +
                              " numbers, expected " + std::to_string(n) + " (" + what + ")");
  }
  return v;
}

}  // namespace

const std::vector<std::string>& head_verifier_feature_names() {
  static const std::vector<std::string> names = {
      "correlation",      // C of the silhouette search
      "skin_share",       // P, share of skin in the window
      "depth_only",       // found without the skin filter (0/1)
      "relief_cm",        // centre-to-rim relief (photometric when fitted), cm
      "relief_t",         // its significance (standard errors, clamped to -10..40)
      "relief_block_cm",  // the block-matching relief, cm
      "relief_block_t",   // its significance (clamped)
      "relief_fitted",    // the block-matching relief fit had enough pixels (0/1)
      "photometric",      // the photometric fit succeeded (0/1)
      "log_width_ratio",  // log(measured / expected width): size in metres
      "log_width_ratio_sq",
      "side_fill",    // in-depth share beside the head
      "above_fill",   // in-depth share above the head
      "below_fill",   // shoulder strip at the head's depth
      "level_share",  // level surface beside the head at its height
      "floor_known",  // a floor plane is known (0/1)
      "height_m",     // centre above the floor (0 without one)
      "height_m_sq",
      "depth_spread_m",  // p90 - p10 of the head's depths
      "measured_fill",   // measured in-slice pixels / ellipse area (disparity confidence)
      "depth_m",         // distance of the head centre
  };
  static const std::vector<std::string> all = [] {
    std::vector<std::string> v = names;
    for (const char* kind : {"shape_dz", "shape_measured"}) {
      for (int r = 0; r < kShapeRows; ++r) {
        for (int c = 0; c < kShapeCols; ++c) {
          v.push_back(std::string(kind) + "_r" + std::to_string(r) + "c" + std::to_string(c));
        }
      }
    }
    return v;
  }();
  return all;
}

std::vector<double> head_verifier_features(const HeadDetection& h) {
  const double wr = std::log(std::max(finite_or(h.width_ratio), 0.05));
  const bool floor = std::isfinite(h.height_m);
  const double height = floor ? h.height_m : 0.0;
  std::vector<double> f = {finite_or(h.correlation),
                           finite_or(h.skin_share),
                           h.depth_only ? 1.0 : 0.0,
                           100 * std::clamp(finite_or(h.relief_m), -0.5, 0.5),
                           clamp_t(h.relief_t),
                           100 * std::clamp(finite_or(h.relief_block_m), -0.5, 0.5),
                           clamp_t(h.relief_block_t),
                           h.relief_fitted ? 1.0 : 0.0,
                           h.relief_photometric ? 1.0 : 0.0,
                           wr,
                           wr * wr,
                           finite_or(h.side_fill),
                           finite_or(h.above_fill),
                           finite_or(h.below_fill, 1.0),
                           finite_or(h.level_share),
                           floor ? 1.0 : 0.0,
                           height,
                           height * height,
                           std::min(finite_or(h.depth_spread_m), 2.0),
                           std::min(finite_or(h.measured_fill), 2.0),
                           finite_or(h.center_left[2])};
  f.reserve(f.size() + 2 * kShapeCells);
  for (size_t k = 0; k < static_cast<size_t>(kShapeCells); ++k) {
    f.push_back(h.shape_measured[k] > 0 ? finite_or(static_cast<double>(h.shape_dz[k]))
                                        : kNoShapeSample);
  }
  for (size_t k = 0; k < static_cast<size_t>(kShapeCells); ++k)
    f.push_back(finite_or(static_cast<double>(h.shape_measured[k])));
  return f;
}

double VerifierTree::evaluate(const std::vector<double>& f) const {
  size_t k = 0;
  while (feature[k] >= 0) {
    k = static_cast<size_t>(f[static_cast<size_t>(feature[k])] <= threshold[k] ? left[k]
                                                                               : right[k]);
  }
  return value[k];
}

double HeadVerifier::logit(const std::vector<double>& f) const {
  assert(f.size() >= weights.size());
  double z = bias;
  for (size_t i = 0; i < weights.size(); ++i) z += weights[i] * (f[i] - mean[i]) / scale[i];
  for (const VerifierTree& t : trees) z += t.evaluate(f);
  return z;
}

double HeadVerifier::probability(const std::vector<double>& f) const {
  return sigmoid(platt_a * logit(f) + platt_b);
}

double HeadVerifier::probability(const HeadDetection& head) const {
  return probability(head_verifier_features(head));
}

namespace {

// The features the photometric fit sets (head_verifier_feature_names) and the ranges
// head_verifier_features clamps them to.
struct FreeFeature {
  size_t index;
  double lo, hi;
};
constexpr FreeFeature kPhotometricFeatures[] = {
    {3, -50.0, 50.0},  // relief_cm: 100 * clamp(relief_m, -0.5, 0.5)
    {4, -10.0, 40.0},  // relief_t: clamp_t
    {8, 0.0, 1.0},     // photometric
};
// ... and level_share, which measure_head_rest measures (with the shape cells, which
// max_probability_over_deferred adds).
constexpr FreeFeature kDeferredFeatures[] = {
    {3, -50.0, 50.0},  // relief_cm
    {4, -10.0, 40.0},  // relief_t
    {8, 0.0, 1.0},     // photometric
    {14, 0.0, 1.0},    // level_share: a share (0 without a floor)
};

// The largest of sign * leaf value of t reachable with f[i] in [lo[i], hi[i]] (lo = hi for the
// fixed features).
double max_leaf(const VerifierTree& t, size_t k, double sign, std::vector<double>& lo,
                std::vector<double>& hi) {
  // Down the nodes where only one side is reachable (every fixed feature's): that side's bound
  // is already within [lo, hi] (hi <= thr, or lo > thr, so lo >= next_up(thr)), nothing to set
  // or restore; a loop instead of a call per node.
  for (;;) {
    const int f = t.feature[k];
    if (f < 0) return sign * t.value[k];
    const auto j = static_cast<size_t>(f);
    const bool left = lo[j] <= t.threshold[k], right = hi[j] > t.threshold[k];
    if (left && right) break;
    if (!left && !right) return -std::numeric_limits<double>::infinity();  // NaN bounds
    k = static_cast<size_t>(left ? t.left[k] : t.right[k]);
  }
  const auto i = static_cast<size_t>(t.feature[k]);
  const double thr = t.threshold[k];
  double best = -std::numeric_limits<double>::infinity();
  if (lo[i] <= thr) {  // some value goes left: f <= thr
    const double saved = hi[i];
    hi[i] = std::min(hi[i], thr);
    best = std::max(best, max_leaf(t, static_cast<size_t>(t.left[k]), sign, lo, hi));
    hi[i] = saved;
  }
  if (hi[i] > thr) {  // some value goes right
    const double saved = lo[i];
    lo[i] = std::max(lo[i], next_up(thr));
    best = std::max(best, max_leaf(t, static_cast<size_t>(t.right[k]), sign, lo, hi));
    lo[i] = saved;
  }
  return best;
}

}  // namespace

double HeadVerifier::max_probability_over_photometric(const std::vector<double>& f) const {
  std::vector<double> lo(f.begin(), f.end()), hi(f.begin(), f.end());
  for (const FreeFeature& free : kPhotometricFeatures) {
    lo[free.index] = free.lo;
    hi[free.index] = free.hi;
  }
  return max_probability_within(lo, hi);
}

double HeadVerifier::max_probability_over_deferred(const std::vector<double>& f) const {
  std::vector<double> lo(f.begin(), f.end()), hi(f.begin(), f.end());
  for (const FreeFeature& free : kDeferredFeatures) {
    lo[free.index] = free.lo;
    hi[free.index] = free.hi;
  }
  const size_t dz = kFormat1Features, share = dz + static_cast<size_t>(kShapeCells);
  for (size_t k = 0; k < static_cast<size_t>(kShapeCells) && share + k < lo.size(); ++k) {
    lo[dz + k] = -1.0;
    hi[dz + k] = kNoShapeSample;
    lo[share + k] = 0.0;
    hi[share + k] = 1.0;
  }
  return max_probability_within(lo, hi);
}

double HeadVerifier::max_probability_within(std::vector<double>& lo,
                                            std::vector<double>& hi) const {
  assert(lo.size() >= weights.size() && hi.size() == lo.size());
  // p grows with the logit when platt_a >= 0, so the largest logit bounds it; with platt_a < 0
  // the smallest one does (the largest of the negated logit).
  const double sign = platt_a >= 0 ? 1.0 : -1.0;
  double z = sign * bias;
  for (size_t i = 0; i < weights.size(); ++i) {
    const double a = weights[i] * (lo[i] - mean[i]) / scale[i];
    const double b = weights[i] * (hi[i] - mean[i]) / scale[i];
    z += std::max(sign * a, sign * b);
  }
  for (const VerifierTree& t : trees) z += max_leaf(t, 0, sign, lo, hi);
  return sigmoid(platt_a * sign * z + platt_b) + kBoundSlack;
}

double HeadVerifier::threshold_at(double depth_m) const {
  if (band_thresholds.empty() || !std::isfinite(depth_m)) return threshold;
  size_t k = 0;
  while (k < band_upper_depth_m.size() && depth_m >= band_upper_depth_m[k]) ++k;
  return band_thresholds[k];
}

void HeadVerifier::validate() const {
  const size_t all = head_verifier_feature_names().size();
  const size_t n = weights.size();
  if (n != all && n != kFormat1Features) {
    throw Error("head verifier: weights holds " + std::to_string(n) + " values, expected " +
                std::to_string(all) + " (format 2) or " + std::to_string(kFormat1Features) +
                " (format 1)");
  }
  const auto check_size = [&](const std::vector<double>& v, const char* name) {
    if (v.size() != n) {
      throw Error(std::string("head verifier: ") + name + " holds " + std::to_string(v.size()) +
                  " values, expected " + std::to_string(n));
    }
    for (size_t i = 0; i < v.size(); ++i) {
      if (!std::isfinite(v[i])) {
        throw Error(std::string("head verifier: ") + name + "[" + std::to_string(i) +
                    "] is not finite");
      }
    }
  };
  check_size(mean, "mean");
  check_size(scale, "scale");
  check_size(weights, "weights");
  for (size_t i = 0; i < n; ++i) {
    if (!(scale[i] > 0)) {
      throw Error("head verifier: scale[" + std::to_string(i) + "] = " + significant(scale[i]) +
                  ": expected > 0");
    }
  }
  if (!std::isfinite(bias) || !std::isfinite(platt_a) || !std::isfinite(platt_b)) {
    throw Error("head verifier: bias, platt_a and platt_b must be finite");
  }
  if (!(threshold >= 0 && threshold <= 1)) {
    throw Error("head verifier: threshold = " + significant(threshold) + ": expected 0..1");
  }
  if (!band_thresholds.empty() || !band_upper_depth_m.empty()) {
    if (band_thresholds.size() != band_upper_depth_m.size() + 1) {
      throw Error("head verifier: band_thresholds holds " + std::to_string(band_thresholds.size()) +
                  " values, expected one more than " + "band_upper_depth_m's " +
                  std::to_string(band_upper_depth_m.size()));
    }
    for (size_t k = 0; k < band_thresholds.size(); ++k) {
      if (!(band_thresholds[k] >= 0 && band_thresholds[k] <= 1)) {
        throw Error("head verifier: band_thresholds[" + std::to_string(k) +
                    "] = " + significant(band_thresholds[k]) + ": expected 0..1");
      }
    }
    for (size_t k = 0; k < band_upper_depth_m.size(); ++k) {
      const double d = band_upper_depth_m[k];
      if (!(std::isfinite(d) && d > 0 && (k == 0 || d > band_upper_depth_m[k - 1]))) {
        throw Error("head verifier: band_upper_depth_m[" + std::to_string(k) +
                    "] = " + significant(d) + ": expected finite, > 0 and ascending");
      }
    }
  }
  for (size_t t = 0; t < trees.size(); ++t) {
    const VerifierTree& tr = trees[t];
    const size_t nodes = tr.feature.size();
    const std::string name = "head verifier: tree " + std::to_string(t);
    if (nodes == 0 || tr.left.size() != nodes || tr.right.size() != nodes ||
        tr.threshold.size() != nodes || tr.value.size() != nodes) {
      throw Error(name + ": its node lists differ in length or are empty");
    }
    for (size_t k = 0; k < nodes; ++k) {
      if (!std::isfinite(tr.threshold[k]) || !std::isfinite(tr.value[k])) {
        throw Error(name + ": node " + std::to_string(k) + " holds a non-finite number");
      }
      if (tr.feature[k] < 0) continue;
      // Children come after their parent: the walk always ends at a leaf.
      if (tr.feature[k] >= static_cast<int>(n) || tr.left[k] <= static_cast<int>(k) ||
          tr.right[k] <= static_cast<int>(k) || tr.left[k] >= static_cast<int>(nodes) ||
          tr.right[k] >= static_cast<int>(nodes)) {
        throw Error(name + ": node " + std::to_string(k) + " has a bad feature or child index");
      }
    }
  }
}

std::string head_verifier_yaml(const HeadVerifier& m) {
  m.validate();
  cv::FileStorage fs(
      ".yml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML);
  fs << "format" << kFormatName;
  const size_t n = m.weights.size();
  // Without bands the format of the feature list (the bytes of files written before format 3).
  fs << "format_version"
     << (m.banded() ? HeadVerifier::kFormatVersion : (n == HeadVerifier::kFormat1Features ? 1 : 2));
  fs << "description"
     << "headloc head verifier: logistic regression on standardised candidate features, Platt "
        "scaled; p = 1 / (1 + exp(-(platt_a z + platt_b))), z = bias + sum w_i (f_i - mean_i) / "
        "scale_i; a head when p >= threshold (docs/head.md, docs/file-formats.md)";
  fs << "features"
     << "[";
  for (size_t i = 0; i < n; ++i) fs << head_verifier_feature_names()[i];
  fs << "]";
  const auto list = [&](const char* key, const std::vector<double>& v) {
    fs << key << "[";
    for (double x : v) fs << x;
    fs << "]";
  };
  list("mean", m.mean);
  list("scale", m.scale);
  list("weights", m.weights);
  fs << "bias" << m.bias;
  // Trees: one map per tree, node lists of equal length (VerifierTree).
  fs << "trees"
     << "[";
  for (const VerifierTree& t : m.trees) {
    fs << "{";
    fs << "feature"
       << "[:";
    for (int v : t.feature) fs << v;
    fs << "]";
    fs << "left"
       << "[:";
    for (int v : t.left) fs << v;
    fs << "]";
    fs << "right"
       << "[:";
    for (int v : t.right) fs << v;
    fs << "]";
    fs << "threshold"
       << "[:";
    for (double v : t.threshold) fs << v;
    fs << "]";
    fs << "value"
       << "[:";
    for (double v : t.value) fs << v;
    fs << "]";
    fs << "}";
  }
  fs << "]";
  fs << "platt_a" << m.platt_a << "platt_b" << m.platt_b;
  fs << "threshold" << m.threshold;
  if (m.banded()) {
    list("band_upper_depth_m", m.band_upper_depth_m);
    list("band_thresholds", m.band_thresholds);
  }
  fs << "target_false_heads_per_frame" << m.target_false_heads_per_frame;
  fs << "provenance"
     << "{";
  for (const auto& [k, v] : m.provenance) fs << k << v;
  fs << "}";
  return fs.releaseAndGetString();
}

void write_head_verifier(const std::filesystem::path& path, const HeadVerifier& model) {
  const std::string text = head_verifier_yaml(model);
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    if (!out) throw FileError(tmp, "cannot write");
  });
}

namespace {

// One tree of the boosted part: its node lists (integers or numbers, each a list).
VerifierTree read_tree(const cv::FileNode& tn, const std::filesystem::path& path) {
  if (!tn.isMap()) throw FileError(path, "key 'trees' must hold maps");
  const auto list = [&](const char* key, bool integers) {
    std::vector<double> v;
    const cv::FileNode l = tn[key];
    if (l.empty() || !l.isSeq()) {
      throw FileError(path, std::string("a tree misses its list '") + key + "'");
    }
    for (const cv::FileNode& e : l) {
      if (integers ? !e.isInt() : (!e.isReal() && !e.isInt())) {
        throw FileError(path, std::string("tree '") + key + "' must hold " +
                                  (integers ? "integers" : "numbers"));
      }
      v.push_back(static_cast<double>(e));
    }
    return v;
  };
  const auto ints = [&](const char* key) {
    const std::vector<double> v = list(key, true);
    return std::vector<int>(v.begin(), v.end());
  };
  VerifierTree t;
  t.feature = ints("feature");
  t.left = ints("left");
  t.right = ints("right");
  t.threshold = list("threshold", false);
  t.value = list("value", false);
  return t;
}

// The 'features' list checked against this build's names for the format; returns their count.
size_t read_feature_count(const cv::FileNode& root, const std::filesystem::path& path,
                          int format_version) {
  const cv::FileNode features = root["features"];
  if (features.empty() || !features.isSeq()) {
    throw FileError(path, "missing key 'features' (the list of feature names)");
  }
  std::vector<std::string> names;
  for (const cv::FileNode& e : features) {
    if (!e.isString()) throw FileError(path, "key 'features' must hold names only");
    names.push_back(static_cast<std::string>(e));
  }
  const std::vector<std::string>& all = head_verifier_feature_names();
  // Format 3 takes either list (the bands are what it adds).
  const bool short_list = format_version == 1 ||
                          (format_version == 3 && names.size() == HeadVerifier::kFormat1Features);
  const std::vector<std::string> expected(
      all.begin(), all.begin() + static_cast<std::ptrdiff_t>(
                                     short_list ? HeadVerifier::kFormat1Features : all.size()));
  if (names != expected) {
    std::string want;
    for (const std::string& n : expected) want += (want.empty() ? "" : ", ") + n;
    throw FileError(path, "key 'features' lists " + std::to_string(names.size()) +
                              " features that differ from this build's " +
                              std::to_string(expected.size()) + " of format " +
                              std::to_string(format_version) + " (" + want + ")");
  }
  return expected.size();
}

// Format 3's thresholds per depth band (refused in older formats).
void read_bands(const cv::FileNode& root, const std::filesystem::path& path, int format_version,
                HeadVerifier& m) {
  const bool has_bands = !root["band_upper_depth_m"].empty() || !root["band_thresholds"].empty();
  if (format_version < 3 && has_bands) {
    throw FileError(path, "keys 'band_upper_depth_m' and 'band_thresholds' need format_version " +
                              std::to_string(HeadVerifier::kFormatVersion));
  }
  if (format_version == 3) {
    const cv::FileNode t = root["band_thresholds"];
    if (t.empty() || !t.isSeq() || t.size() < 2) {
      throw FileError(path, "key 'band_thresholds' must be a list of at least 2 numbers");
    }
    m.band_thresholds = read_numbers(root, path, "band_thresholds", t.size(), "one per band");
    m.band_upper_depth_m = read_numbers(root, path, "band_upper_depth_m",
                                        m.band_thresholds.size() - 1, "one fewer than bands");
  }
}

}  // namespace

HeadVerifier parse_head_verifier(const std::string& yaml, const std::filesystem::path& path) {
  HeadVerifier m;
  cv::FileStorage fs;
  try {
    if (yaml.empty() || !fs.open(yaml, cv::FileStorage::READ | cv::FileStorage::MEMORY |
                                           cv::FileStorage::FORMAT_YAML)) {
      throw FileError(path, "cannot be read as a head verifier (OpenCV YAML expected)");
    }
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("not a valid head verifier YAML file: ") + e.what());
  }
  try {
    const cv::FileNode root = fs.root();
    const cv::FileNode format = root["format"];
    if (format.empty() || !format.isString() || static_cast<std::string>(format) != kFormatName) {
      throw FileError(path, std::string("key 'format' must be \"") + kFormatName + "\"");
    }
    const cv::FileNode version = root["format_version"];
    if (version.empty() || !version.isInt()) {
      throw FileError(path, "missing key 'format_version' (an integer)");
    }
    const int format_version = static_cast<int>(version);
    if (format_version < 1 || format_version > HeadVerifier::kFormatVersion) {
      throw FileError(path, "head verifier format version " + std::to_string(format_version) +
                                ", this build reads 1 to " +
                                std::to_string(HeadVerifier::kFormatVersion));
    }
    const size_t n_features = read_feature_count(root, path, format_version);
    m.mean = read_numbers(root, path, "mean", n_features);
    m.scale = read_numbers(root, path, "scale", n_features);
    m.weights = read_numbers(root, path, "weights", n_features);
    m.bias = read_number(root, path, "bias");
    const cv::FileNode trees = root["trees"];
    if (trees.empty() || !trees.isSeq()) {
      throw FileError(path, "missing key 'trees' (a list, empty for none)");
    }
    for (const cv::FileNode& tn : trees) m.trees.push_back(read_tree(tn, path));
    m.platt_a = read_number(root, path, "platt_a");
    m.platt_b = read_number(root, path, "platt_b");
    m.threshold = read_number(root, path, "threshold");
    m.target_false_heads_per_frame = read_number(root, path, "target_false_heads_per_frame");
    read_bands(root, path, format_version, m);
    const cv::FileNode prov = root["provenance"];
    if (!prov.empty() && prov.isMap()) {
      for (const cv::FileNode& e : prov) {
        if (e.isString()) m.provenance[e.name()] = static_cast<std::string>(e);
      }
    }
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("malformed head verifier: ") + e.what());
  }
  try {
    m.validate();
  } catch (const FileError&) {
    throw;
  } catch (const Error& e) {
    throw FileError(path, e.what());
  }
  return m;
}

HeadVerifier read_head_verifier(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path))
    throw FileError(path, "no such file (head verifier expected)");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "cannot open");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return parse_head_verifier(text, path);
}

std::shared_ptr<const HeadVerifier> shipped_head_verifier() {
  // Parsed once, never changed: immutable, so it is not mutable global state.
  static const std::shared_ptr<const HeadVerifier> shipped =
      []() -> std::shared_ptr<const HeadVerifier> {
    const std::string yaml = shipped_head_verifier_yaml();
    if (yaml.empty()) return nullptr;
    return std::make_shared<const HeadVerifier>(
        parse_head_verifier(yaml, "models/head_verifier.yml (built in)"));
  }();
  return shipped;
}

// ---- Training ---------------------------------------------------------------------------------

void VerifierTrainingOptions::validate() const {
  require_option(l2 >= 0, "l2", significant(l2), ">= 0");
  require_option(max_iterations >= 1 && max_iterations <= 1000, "max_iterations",
                 std::to_string(max_iterations), "1..1000");
  require_option(target_false_heads_per_frame >= 0, "target_false_heads_per_frame",
                 significant(target_false_heads_per_frame), ">= 0");
  require_option(threshold_step > 0 && threshold_step <= 0.5, "threshold_step",
                 significant(threshold_step), "(0, 0.5]");
  require_option(trees >= 0 && trees <= 10000, "trees", std::to_string(trees), "0..10000");
  require_option(tree_depth >= 1 && tree_depth <= 8, "tree_depth", std::to_string(tree_depth),
                 "1..8");
  require_option(shrinkage > 0 && shrinkage <= 1, "shrinkage", significant(shrinkage), "(0, 1]");
  require_option(tree_l2 >= 0, "tree_l2", significant(tree_l2), ">= 0");
  require_option(min_leaf_samples >= 1, "min_leaf_samples", std::to_string(min_leaf_samples),
                 ">= 1");
  const std::vector<std::string>& names = head_verifier_feature_names();
  require_option(
      features == 0 || features == HeadVerifier::kFormat1Features || features == names.size(),
      "features", std::to_string(features),
      "0, " + std::to_string(HeadVerifier::kFormat1Features) + " or " +
          std::to_string(names.size()));
  const size_t used = features == 0 ? names.size() : features;
  for (const std::string& e : excluded) {
    const auto it = std::find(names.begin(), names.end(), e);
    require_option(it != names.end() && static_cast<size_t>(it - names.begin()) < used, "excluded",
                   e, "a feature name the model reads");
  }
}

namespace {

struct Samples {
  std::vector<std::vector<double>> x;
  std::vector<double> y;
  int left_out = 0;
};

Samples samples_of(const std::vector<VerifierFrame>& frames) {
  Samples s;
  for (const VerifierFrame& f : frames) {
    for (const VerifierCandidate& c : f.candidates) {
      if (c.truth < 0 && c.near_truth) {
        ++s.left_out;
        continue;
      }
      s.x.push_back(head_verifier_features(c.head));
      s.y.push_back(c.truth >= 0 ? 1.0 : 0.0);
    }
  }
  return s;
}

// Platt scaling: (a, b) maximising the likelihood of targets t_i (Platt's smoothed labels) under
// p_i = sigmoid(a z_i + b), by Newton's method with a tiny ridge.
void fit_platt(const std::vector<double>& z, const std::vector<double>& y, double* a, double* b) {
  double n_pos = 0, n_neg = 0;
  for (double v : y) (v > 0.5 ? n_pos : n_neg) += 1;
  const double t_pos = (n_pos + 1) / (n_pos + 2), t_neg = 1 / (n_neg + 2);
  double pa = 1, pb = 0;
  for (int it = 0; it < 100; ++it) {
    double g0 = 0, g1 = 0, h00 = 1e-9, h01 = 0, h11 = 1e-9;
    for (size_t i = 0; i < z.size(); ++i) {
      const double t = y[i] > 0.5 ? t_pos : t_neg;
      const double p = sigmoid(pa * z[i] + pb);
      const double w = std::max(p * (1 - p), 1e-12);
      g0 += (t - p) * z[i];
      g1 += t - p;
      h00 += w * z[i] * z[i];
      h01 += w * z[i];
      h11 += w;
    }
    const double det = h00 * h11 - h01 * h01;
    if (!(std::abs(det) > 0)) break;
    const double step_a = (h11 * g0 - h01 * g1) / det, step_b = (h00 * g1 - h01 * g0) / det;
    pa += step_a;
    pb += step_b;
    if (std::abs(step_a) < 1e-12 && std::abs(step_b) < 1e-12) break;
  }
  *a = pa;
  *b = pb;
}

// One regression tree of gradient boosting (second order: leaf value -G / (H + l2), splits by the
// largest gain G_L^2/(H_L+l2) + G_R^2/(H_R+l2) - G^2/(H+l2)), grown depth first; nodes are numbered
// in creation order, so children follow their parent. Ties go to the lower feature, then the
// lower threshold: the result depends on the data only.
// sorted[f] holds every sample index ordered by (x[i][f], i), computed once for all trees; a
// node reads its own samples in that order (in_node), which is the order a sort of the node's
// samples by the same key gives: the same trees as sorting at every node, at O(samples) a feature.
struct TreeGrower {
  const std::vector<std::vector<double>>& x;
  const std::vector<double>& g;
  const std::vector<double>& h;
  const VerifierTrainingOptions& o;
  const std::vector<std::vector<std::uint32_t>>& sorted;
  std::vector<std::uint8_t>& in_node;       // scratch, all 0 between calls
  const std::vector<std::uint8_t>& usable;  // per feature: a split may use it
  VerifierTree tree;

  int grow(std::vector<size_t>& idx, int depth) {
    const int node = static_cast<int>(tree.feature.size());
    tree.feature.push_back(-1);
    tree.left.push_back(-1);
    tree.right.push_back(-1);
    tree.threshold.push_back(0);
    tree.value.push_back(0);
    double g_sum = 0, h_sum = 0;
    for (size_t i : idx) {
      g_sum += g[i];
      h_sum += h[i];
    }
    tree.value[static_cast<size_t>(node)] = -o.shrinkage * g_sum / (h_sum + o.tree_l2);
    if (depth >= o.tree_depth || idx.size() < 2 * static_cast<size_t>(o.min_leaf_samples)) {
      return node;
    }
    const double parent = g_sum * g_sum / (h_sum + o.tree_l2);
    double best_gain = 1e-9, best_thr = 0;
    int best_f = -1;
    const size_t nf = usable.size();
    std::vector<size_t> order;
    order.reserve(idx.size());
    for (size_t i : idx) in_node[i] = 1;
    for (size_t f = 0; f < nf; ++f) {
      if (!usable[f]) continue;
      if (sorted.empty()) {  // the reference: sort the node's samples
        order = idx;
        std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
          return x[a][f] < x[b][f] || (x[a][f] == x[b][f] && a < b);
        });
      } else {
        order.clear();
        for (std::uint32_t i : sorted[f]) {
          if (in_node[i]) order.push_back(i);
        }
      }
      double gl = 0, hl = 0;
      for (size_t k = 0; k + 1 < order.size(); ++k) {
        gl += g[order[k]];
        hl += h[order[k]];
        const double v = x[order[k]][f], next = x[order[k + 1]][f];
        if (v == next) continue;
        const size_t nl = k + 1, nr = order.size() - nl;
        if (nl < static_cast<size_t>(o.min_leaf_samples) ||
            nr < static_cast<size_t>(o.min_leaf_samples)) {
          continue;
        }
        const double gr = g_sum - gl, hr = h_sum - hl;
        const double gain = gl * gl / (hl + o.tree_l2) + gr * gr / (hr + o.tree_l2) - parent;
        if (gain > best_gain) {
          best_gain = gain;
          best_f = static_cast<int>(f);
          best_thr = 0.5 * (v + next);
        }
      }
    }
    for (size_t i : idx) in_node[i] = 0;
    if (best_f < 0) return node;
    std::vector<size_t> left, right;
    for (size_t i : idx) {
      (x[i][static_cast<size_t>(best_f)] <= best_thr ? left : right).push_back(i);
    }
    idx.clear();
    idx.shrink_to_fit();
    tree.feature[static_cast<size_t>(node)] = best_f;
    tree.threshold[static_cast<size_t>(node)] = best_thr;
    const int l = grow(left, depth + 1);
    tree.left[static_cast<size_t>(node)] = l;
    const int r = grow(right, depth + 1);
    tree.right[static_cast<size_t>(node)] = r;
    return node;
  }
};

}  // namespace

namespace {

int count_heads(const Samples& s) {
  int pos = 0;
  for (double v : s.y) pos += v > 0.5 ? 1 : 0;
  return pos;
}

void require_both_kinds(const Samples& s, const char* which) {
  const int pos = count_heads(s);
  if (pos == 0 || pos == static_cast<int>(s.y.size())) {
    throw Error(std::string("head verifier training: the ") + which + " frames hold " +
                std::to_string(pos) + " heads among " + std::to_string(s.y.size()) +
                " candidates (both kinds are needed)");
  }
}

// Each feature's mean and standard deviation over the fit samples (1 for a constant feature: its
// weight then stays ~0).
void fit_standardisation(const Samples& s, size_t k, HeadVerifier& m) {
  const size_t n = s.x.size();
  m.mean.assign(k, 0);
  m.scale.assign(k, 0);
  for (const auto& x : s.x) {
    for (size_t j = 0; j < k; ++j) m.mean[j] += x[j];
  }
  for (size_t j = 0; j < k; ++j) m.mean[j] /= static_cast<double>(n);
  for (const auto& x : s.x) {
    for (size_t j = 0; j < k; ++j) m.scale[j] += (x[j] - m.mean[j]) * (x[j] - m.mean[j]);
  }
  for (size_t j = 0; j < k; ++j) {
    m.scale[j] = std::sqrt(m.scale[j] / static_cast<double>(n));
    if (!(m.scale[j] > 1e-9)) m.scale[j] = 1;
  }
}

// L2-regularised logistic regression on the standardised features by Newton's method (the bias
// unregularised); returns the iterations taken.
int fit_logistic(const Samples& s, const VerifierTrainingOptions& o,
                 const std::vector<std::uint8_t>& usable, HeadVerifier& m) {
  const size_t n = s.x.size(), k = m.mean.size();
  // Standardised design matrix with the bias column last.
  Eigen::MatrixXd design(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(k + 1));
  Eigen::VectorXd y(static_cast<Eigen::Index>(n));
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < k; ++j) {
      // An excluded feature's column is 0: its gradient is 0, so its weight stays 0.
      design(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
          usable[j] ? (s.x[i][j] - m.mean[j]) / m.scale[j] : 0.0;
    }
    design(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(k)) = 1;
    y[static_cast<Eigen::Index>(i)] = s.y[i];
  }
  Eigen::VectorXd w = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(k + 1));
  Eigen::VectorXd ridge = Eigen::VectorXd::Constant(static_cast<Eigen::Index>(k + 1), o.l2);
  ridge[static_cast<Eigen::Index>(k)] = 1e-9;
  int iterations = 0;
  for (; iterations < o.max_iterations; ++iterations) {
    const Eigen::VectorXd z = design * w;
    Eigen::VectorXd p(z.size()), wt(z.size());
    for (Eigen::Index i = 0; i < z.size(); ++i) {
      p[i] = sigmoid(z[i]);
      wt[i] = std::max(p[i] * (1 - p[i]), 1e-12);
    }
    const Eigen::VectorXd g = design.transpose() * (y - p) - ridge.cwiseProduct(w);
    Eigen::MatrixXd hessian = design.transpose() * wt.asDiagonal() * design;
    hessian.diagonal() += ridge;
    const Eigen::VectorXd step = hessian.ldlt().solve(g);
    w += step;
    if (step.cwiseAbs().maxCoeff() < 1e-10) {
      ++iterations;
      break;
    }
  }
  m.weights.assign(k, 0);
  for (size_t j = 0; j < k; ++j) m.weights[j] = w[static_cast<Eigen::Index>(j)];
  m.bias = w[static_cast<Eigen::Index>(k)];
  return iterations;
}

// Gradient-boosted regression trees on the logistic loss, starting from the regression's logit.
void fit_boosted_trees(const Samples& s, const VerifierTrainingOptions& o,
                       const std::vector<std::uint8_t>& usable, HeadVerifier& m) {
  const size_t n = s.x.size();
  std::vector<double> margin(n), grad(n), hess(n);
  for (size_t i = 0; i < n; ++i) margin[i] = m.logit(s.x[i]);
  const size_t nf = s.x.empty() || !o.presort ? 0 : usable.size();
  std::vector<std::vector<std::uint32_t>> sorted(nf);
  for (size_t f = 0; f < nf; ++f) {
    if (!usable[f]) continue;
    sorted[f].resize(n);
    for (size_t i = 0; i < n; ++i) sorted[f][i] = static_cast<std::uint32_t>(i);
    std::sort(sorted[f].begin(), sorted[f].end(), [&](std::uint32_t a, std::uint32_t b) {
      return s.x[a][f] < s.x[b][f] || (s.x[a][f] == s.x[b][f] && a < b);
    });
  }
  std::vector<std::uint8_t> in_node(n, 0);
  for (int round = 0; round < o.trees; ++round) {
    for (size_t i = 0; i < n; ++i) {
      const double p = sigmoid(margin[i]);
      grad[i] = p - s.y[i];
      hess[i] = std::max(p * (1 - p), 1e-12);
    }
    std::vector<size_t> all(n);
    for (size_t i = 0; i < n; ++i) all[i] = i;
    TreeGrower grower{s.x, grad, hess, o, sorted, in_node, usable, {}};
    grower.grow(all, 0);
    if (grower.tree.feature.size() == 1) break;  // no split gains anything
    for (size_t i = 0; i < n; ++i) margin[i] += grower.tree.evaluate(s.x[i]);
    m.trees.push_back(std::move(grower.tree));
  }
}

// Platt scaling of the model's logit on the validation samples.
void fit_calibration(const Samples& v, HeadVerifier& m) {
  std::vector<double> z(v.x.size());
  m.platt_a = 1;
  m.platt_b = 0;
  for (size_t i = 0; i < v.x.size(); ++i) z[i] = m.logit(v.x[i]);
  fit_platt(z, v.y, &m.platt_a, &m.platt_b);
}

// The threshold: the lowest on the grid whose replay of the validation frames stays within the
// false-head budget (1 when none does); returns that replay.
VerifierReplay choose_threshold(const std::vector<VerifierFrame>& validation,
                                const VerifierTrainingOptions& o, HeadVerifier& m) {
  HeadLocatorOptions lo;
  lo.decision = HeadDecision::kHandCuts;  // only the suppression options are read
  m.threshold = 1;
  VerifierReplay chosen = replay_verifier(validation, m, 1.0, lo);
  const int steps = static_cast<int>(std::floor((1 - 1e-9) / o.threshold_step));
  for (int i = 1; i <= steps; ++i) {
    const double t = i * o.threshold_step;
    const VerifierReplay r = replay_verifier(validation, m, t, lo);
    if (r.false_heads_per_frame() <= o.target_false_heads_per_frame) {
      m.threshold = t;
      return r;
    }
  }
  return chosen;
}

}  // namespace

HeadVerifier train_head_verifier(const std::vector<VerifierFrame>& fit,
                                 const std::vector<VerifierFrame>& validation,
                                 const VerifierTrainingOptions& o,
                                 VerifierTrainingSummary* summary) {
  o.validate();
  const Samples s = samples_of(fit);
  require_both_kinds(s, "fit");
  HeadVerifier m;
  m.target_false_heads_per_frame = o.target_false_heads_per_frame;
  const std::vector<std::string>& names = head_verifier_feature_names();
  const size_t k = o.features == 0 ? names.size() : o.features;
  std::vector<std::uint8_t> usable(k, 1);
  for (const std::string& e : o.excluded) {
    usable[static_cast<size_t>(std::find(names.begin(), names.end(), e) - names.begin())] = 0;
  }
  fit_standardisation(s, k, m);
  const int iterations = fit_logistic(s, o, usable, m);
  fit_boosted_trees(s, o, usable, m);
  const Samples v = samples_of(validation);
  require_both_kinds(v, "validation");
  fit_calibration(v, m);
  const VerifierReplay chosen = choose_threshold(validation, o, m);
  if (summary != nullptr) {
    const int pos = count_heads(s);
    summary->positives = pos;
    summary->negatives = static_cast<int>(s.x.size()) - pos;
    summary->left_out = s.left_out;
    summary->iterations = iterations;
    summary->validation = chosen;
  }
  return m;
}

VerifierReplay replay_verifier(const std::vector<VerifierFrame>& frames, const HeadVerifier& model,
                               double threshold, const HeadLocatorOptions& options) {
  VerifierReplay r;
  for (const VerifierFrame& f : frames) {
    ++r.frames;
    r.required += static_cast<int>(f.required.size());
    std::vector<HeadDetection> accepted;
    std::set<int> found;
    for (const VerifierCandidate& c : f.candidates) {
      const HeadDetection& h = c.head;
      if (overlaps_kept(h.box, h.center_left[2], accepted, options)) continue;
      if (model.probability(h) < threshold) continue;
      const cv::Point2d centre(h.box.x + 0.5 * h.box.width, h.box.y + 0.5 * h.box.height);
      if (inside_an_accepted_head(centre, h.center_left[2], accepted)) continue;
      accepted.push_back(h);
      ++r.accepted;
      if (c.truth >= 0 && found.insert(c.truth).second) {
        if (std::find(f.required.begin(), f.required.end(), c.truth) != f.required.end()) {
          ++r.found;
        }
      } else {
        ++r.false_heads;
      }
    }
  }
  return r;
}

// ---- Distance-banded thresholds -----------------------------------------------------------------

void BandThresholdOptions::validate() const {
  for (size_t k = 0; k < band_upper_depth_m.size(); ++k) {
    const double d = band_upper_depth_m[k];
    require_option(std::isfinite(d) && d > 0 && (k == 0 || d > band_upper_depth_m[k - 1]),
                   "band_upper_depth_m", significant(d), "finite, > 0 and ascending");
  }
  require_option(target_false_heads_per_frame >= 0, "target_false_heads_per_frame",
                 significant(target_false_heads_per_frame), ">= 0");
  require_option(threshold_step > 0 && threshold_step <= 0.5, "threshold_step",
                 significant(threshold_step), "(0, 0.5]");
}

namespace {

size_t band_of(const std::vector<double>& upper, double depth_m) {
  size_t k = 0;
  if (!std::isfinite(depth_m)) return upper.size();  // as threshold_at: counted in the last band
  while (k < upper.size() && depth_m >= upper[k]) ++k;
  return k;
}

// The frames with each candidate's p and band computed once, replayed for many thresholds.
struct PreparedFrames {
  const std::vector<VerifierFrame>* frames = nullptr;
  std::vector<std::vector<double>> p;
  std::vector<std::vector<std::uint8_t>> band;
  std::vector<double> upper;
};

PreparedFrames prepare(const std::vector<VerifierFrame>& frames, const HeadVerifier& model,
                       const std::vector<double>& upper) {
  PreparedFrames pf;
  pf.frames = &frames;
  pf.upper = upper;
  for (const VerifierFrame& f : frames) {
    std::vector<double> p;
    std::vector<std::uint8_t> b;
    for (const VerifierCandidate& c : f.candidates) {
      p.push_back(model.probability(c.head));
      b.push_back(static_cast<std::uint8_t>(band_of(upper, c.head.center_left[2])));
    }
    pf.p.push_back(std::move(p));
    pf.band.push_back(std::move(b));
  }
  return pf;
}

// The replay of replay_verifier with thresholds[band of the candidate] (one per band).
VerifierReplay replay_prepared(const PreparedFrames& pf, const std::vector<double>& thresholds,
                               const HeadLocatorOptions& options,
                               std::vector<VerifierReplay>* bands = nullptr) {
  VerifierReplay r;
  if (bands != nullptr) bands->assign(thresholds.size(), VerifierReplay{});
  const std::vector<VerifierFrame>& frames = *pf.frames;
  std::vector<HeadDetection> accepted;
  for (size_t i = 0; i < frames.size(); ++i) {
    const VerifierFrame& f = frames[i];
    ++r.frames;
    r.required += static_cast<int>(f.required.size());
    const bool depths = f.required_depth_m.size() == f.required.size();
    if (bands != nullptr) {
      for (VerifierReplay& b : *bands) ++b.frames;
      for (size_t j = 0; depths && j < f.required.size(); ++j) {
        ++(*bands)[band_of(pf.upper, f.required_depth_m[j])].required;
      }
    }
    accepted.clear();
    std::set<int> found;
    for (size_t j = 0; j < f.candidates.size(); ++j) {
      const size_t b = pf.band[i][j];
      if (pf.p[i][j] < thresholds[b]) continue;
      const VerifierCandidate& c = f.candidates[j];
      const HeadDetection& h = c.head;
      if (overlaps_kept(h.box, h.center_left[2], accepted, options)) continue;
      const cv::Point2d centre(h.box.x + 0.5 * h.box.width, h.box.y + 0.5 * h.box.height);
      if (inside_an_accepted_head(centre, h.center_left[2], accepted)) continue;
      accepted.push_back(h);
      ++r.accepted;
      if (bands != nullptr) ++(*bands)[b].accepted;
      if (c.truth >= 0 && found.insert(c.truth).second) {
        const auto it = std::find(f.required.begin(), f.required.end(), c.truth);
        if (it != f.required.end()) {
          ++r.found;
          const size_t j_req = static_cast<size_t>(it - f.required.begin());
          if (bands != nullptr && depths) {
            ++(*bands)[band_of(pf.upper, f.required_depth_m[j_req])].found;
          }
        }
      } else {
        ++r.false_heads;
        if (bands != nullptr) ++(*bands)[b].false_heads;
      }
    }
  }
  return r;
}

// A greedy move's merit: heads gained (or false heads removed) per unit of the other, a move
// costing nothing first, then the larger gain, then the smaller move.
struct Move {
  bool valid = false;
  bool free = false;
  double ratio = 0;
  int gain = 0, distance = 0;
  size_t band = 0;
  int index = 0;
  bool better_than(const Move& o) const {
    if (!o.valid) return true;
    if (free != o.free) return free;
    if (!free && ratio != o.ratio) return ratio > o.ratio;
    if (gain != o.gain) return gain > o.gain;
    return distance < o.distance;  // then the lower band (visited first)
  }
};

// Band `band` moved `distance` grid steps to `index`, gaining `gain` (> 0: heads found when
// lowering, false heads removed when raising) for `cost` (false heads added, heads lost).
Move band_move(int gain, int cost, int distance, size_t band, int index) {
  Move m;
  m.valid = true;
  m.gain = gain;
  m.free = cost <= 0;
  m.ratio = m.free ? 0 : double(gain) / cost;
  m.distance = distance;
  m.band = band;
  m.index = index;
  return m;
}

int grid_top(double step) { return static_cast<int>(std::floor((1 - 1e-9) / step)) + 1; }
double grid_value(int index, double step) { return index >= grid_top(step) ? 1.0 : index * step; }

}  // namespace

VerifierReplay replay_verifier_banded(const std::vector<VerifierFrame>& frames,
                                      const HeadVerifier& model, const HeadLocatorOptions& options,
                                      const std::vector<double>* thresholds,
                                      std::vector<VerifierReplay>* bands) {
  const std::vector<double> flat = {model.threshold};
  const std::vector<double>& t =
      thresholds != nullptr ? *thresholds : (model.banded() ? model.band_thresholds : flat);
  const std::vector<double> none;
  const std::vector<double>& upper = t.size() > 1 ? model.band_upper_depth_m : none;
  if (upper.size() + 1 != t.size()) {
    throw Error("replay_verifier_banded: " + std::to_string(t.size()) + " thresholds for " +
                std::to_string(upper.size() + 1) + " bands");
  }
  return replay_prepared(prepare(frames, model, upper), t, options, bands);
}

std::vector<double> allocate_band_thresholds(const std::vector<VerifierFrame>& frames,
                                             const HeadVerifier& model,
                                             const BandThresholdOptions& o,
                                             const HeadLocatorOptions& lo, VerifierReplay* replay) {
  o.validate();
  const PreparedFrames pf = prepare(frames, model, o.band_upper_depth_m);
  const size_t bands = o.band_upper_depth_m.size() + 1;
  const int top = grid_top(o.threshold_step);
  std::vector<int> index(bands, top);
  std::vector<double> t(bands, 1.0);
  VerifierReplay current = replay_prepared(pf, t, lo);
  for (;;) {
    Move best;
    for (size_t b = 0; b < bands; ++b) {
      std::vector<double> trial = t;
      for (int g = index[b] - 1; g >= 1; --g) {
        trial[b] = grid_value(g, o.threshold_step);
        const VerifierReplay r = replay_prepared(pf, trial, lo);
        if (r.false_heads_per_frame() > o.target_false_heads_per_frame) continue;
        const int gain = r.found - current.found;
        if (gain <= 0) continue;
        const Move m = band_move(gain, r.false_heads - current.false_heads, index[b] - g, b, g);
        if (m.better_than(best)) best = m;
      }
    }
    if (!best.valid) break;
    index[best.band] = best.index;
    t[best.band] = grid_value(best.index, o.threshold_step);
    current = replay_prepared(pf, t, lo);
  }
  if (replay != nullptr) *replay = current;
  return t;
}

std::vector<double> raise_band_thresholds(const std::vector<VerifierFrame>& frames,
                                          const HeadVerifier& model, std::vector<double> t,
                                          const BandThresholdOptions& o,
                                          const HeadLocatorOptions& lo, VerifierReplay* replay) {
  o.validate();
  const size_t bands = o.band_upper_depth_m.size() + 1;
  if (t.size() != bands) {
    throw Error("raise_band_thresholds: " + std::to_string(t.size()) + " thresholds for " +
                std::to_string(bands) + " bands");
  }
  const PreparedFrames pf = prepare(frames, model, o.band_upper_depth_m);
  const int top = grid_top(o.threshold_step);
  std::vector<int> index(bands);
  for (size_t b = 0; b < bands; ++b) {
    index[b] = std::min(top, static_cast<int>(std::ceil(t[b] / o.threshold_step - 1e-6)));
  }
  VerifierReplay current = replay_prepared(pf, t, lo);
  while (current.false_heads_per_frame() > o.target_false_heads_per_frame) {
    Move best;
    for (size_t b = 0; b < bands; ++b) {
      std::vector<double> trial = t;
      for (int g = index[b] + 1; g <= top; ++g) {
        trial[b] = grid_value(g, o.threshold_step);
        const VerifierReplay r = replay_prepared(pf, trial, lo);
        const int gain = current.false_heads - r.false_heads;
        if (gain <= 0) continue;
        const Move m = band_move(gain, current.found - r.found, g - index[b], b, g);
        if (m.better_than(best)) best = m;
      }
    }
    if (!best.valid) break;  // every band at 1: nothing left to raise
    index[best.band] = best.index;
    t[best.band] = grid_value(best.index, o.threshold_step);
    current = replay_prepared(pf, t, lo);
  }
  if (replay != nullptr) *replay = current;
  return t;
}

}  // namespace headloc
