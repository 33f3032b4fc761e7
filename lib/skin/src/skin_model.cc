#include "headloc/skin/skin_model.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <opencv2/core/persistence.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr const char* kFormatName = "headloc-skin-model";
constexpr int kMinBins = 2;
constexpr int kMaxBins = 256;
// Counts up to this value are stored as integers (exactly); larger or fractional ones as doubles.
constexpr double kMaxIntCount = 2147483647.0;

// Separable Gaussian blur of a dense bins[0] x bins[1] x bins[2] histogram, truncated at 3 sigma,
// zero outside the histogram.
std::vector<double> smooth(const std::vector<double>& h, const std::array<int, 3>& bins,
                           double sigma) {
  if (sigma <= 0) return h;
  const int radius = std::max(1, static_cast<int>(std::ceil(3 * sigma)));
  std::vector<double> w(2 * radius + 1);
  double sum = 0;
  for (int k = -radius; k <= radius; ++k) {
    w[k + radius] = std::exp(-0.5 * k * k / (sigma * sigma));
    sum += w[k + radius];
  }
  for (double& x : w) x /= sum;
  std::vector<double> src = h;
  std::vector<double> dst(h.size());
  const int stride[3] = {bins[1] * bins[2], bins[2], 1};
  for (int axis = 0; axis < 3; ++axis) {
    for (int i0 = 0; i0 < bins[0]; ++i0)
      for (int i1 = 0; i1 < bins[1]; ++i1)
        for (int i2 = 0; i2 < bins[2]; ++i2) {
          const int idx[3] = {i0, i1, i2};
          const int base = i0 * stride[0] + i1 * stride[1] + i2;
          double acc = 0;
          for (int k = -radius; k <= radius; ++k) {
            const int j = idx[axis] + k;
            if (j < 0 || j >= bins[axis]) continue;
            acc += w[k + radius] * src[base + k * stride[axis]];
          }
          dst[base] = acc;
        }
    std::swap(src, dst);
  }
  return src;
}

template <typename T>
T read_scalar(const cv::FileNode& parent, const std::filesystem::path& path, const char* key) {
  const cv::FileNode node = parent[key];
  if (node.empty()) throw FileError(path, std::string("missing key '") + key + "'");
  if constexpr (std::is_same_v<T, std::string>) {
    if (!node.isString()) throw FileError(path, std::string("key '") + key + "' must be a string");
    return static_cast<std::string>(node);
  } else if constexpr (std::is_integral_v<T>) {
    if (!node.isInt()) throw FileError(path, std::string("key '") + key + "' must be an integer");
    return static_cast<T>(static_cast<int>(node));
  } else {
    if (!node.isReal() && !node.isInt())
      throw FileError(path, std::string("key '") + key + "' must be a number");
    return static_cast<T>(static_cast<double>(node));
  }
}

}  // namespace

std::string to_string(SkinColorSpace space) {
  switch (space) {
    case SkinColorSpace::kNormalizedRgb:
      return "normalized-rgb";
    case SkinColorSpace::kNormalizedRgIntensity:
      return "normalized-rg-intensity";
    case SkinColorSpace::kYCrCb:
      return "ycrcb";
    case SkinColorSpace::kRgb:
      return "rgb";
  }
  return "?";
}

SkinColorSpace parse_skin_color_space(const std::string& text) {
  for (SkinColorSpace s : {SkinColorSpace::kNormalizedRgb, SkinColorSpace::kNormalizedRgIntensity,
                           SkinColorSpace::kYCrCb, SkinColorSpace::kRgb})
    if (text == to_string(s)) return s;
  throw OptionError("color space = '" + text +
                    "': expected normalized-rgb, normalized-rg-intensity, ycrcb or rgb");
}

std::string to_string(SkinDecision decision) {
  return decision == SkinDecision::kNonEmptyBucket ? "non-empty-bucket" : "likelihood-ratio";
}

SkinDecision parse_skin_decision(const std::string& text) {
  if (text == "non-empty-bucket") return SkinDecision::kNonEmptyBucket;
  if (text == "likelihood-ratio") return SkinDecision::kLikelihoodRatio;
  throw OptionError("decision = '" + text + "': expected non-empty-bucket or likelihood-ratio");
}

void SkinModel::validate() const {
  for (int i = 0; i < 3; ++i)
    if (bins[i] < kMinBins || bins[i] > kMaxBins)
      throw Error("skin model: bins[" + std::to_string(i) + "] = " + std::to_string(bins[i]) +
                  ": expected " + std::to_string(kMinBins) + ".." + std::to_string(kMaxBins));
  const size_t n = static_cast<size_t>(bucket_count());
  if (skin_counts.size() != n || nonskin_counts.size() != n)
    throw Error("skin model: histograms hold " + std::to_string(skin_counts.size()) + " and " +
                std::to_string(nonskin_counts.size()) + " buckets, expected " + std::to_string(n) +
                " (bins " + std::to_string(bins[0]) + "x" + std::to_string(bins[1]) + "x" +
                std::to_string(bins[2]) + ")");
  double skin = 0, nonskin = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!(skin_counts[i] >= 0) || !std::isfinite(skin_counts[i]) || !(nonskin_counts[i] >= 0) ||
        !std::isfinite(nonskin_counts[i]))
      throw Error("skin model: bucket " + std::to_string(i) +
                  " has a negative or non-finite count");
    skin += skin_counts[i];
    nonskin += nonskin_counts[i];
  }
  if (!(skin > 0)) throw Error("skin model: no skin sample in the histogram");
  if (decision == SkinDecision::kLikelihoodRatio && !(nonskin > 0))
    throw Error(
        "skin model: decision = likelihood-ratio needs non-skin counts, but the non-skin "
        "histogram is empty (train with masks, non-skin rects or pixel tables, or use "
        "non-empty-bucket)");
  if (!std::isfinite(threshold))
    throw Error("skin model: threshold = " + significant(threshold) + ": expected a finite number");
  if (!(smoothing_sigma >= 0) || smoothing_sigma > 16)
    throw Error("skin model: smoothing_sigma = " + significant(smoothing_sigma) +
                ": expected 0..16 buckets");
  if (!(pseudo_count >= 0) || !std::isfinite(pseudo_count))
    throw Error("skin model: pseudo_count = " + significant(pseudo_count) + ": expected >= 0");
  if (decision == SkinDecision::kLikelihoodRatio && pseudo_count == 0 && smoothing_sigma == 0)
    throw Error(
        "skin model: a likelihood-ratio model needs pseudo_count > 0 or smoothing_sigma > 0 "
        "(empty buckets would give log 0)");
}

std::array<double, 3> skin_color_coords(SkinColorSpace space, double b, double g, double r) {
  switch (space) {
    case SkinColorSpace::kNormalizedRgb: {
      const double len = std::sqrt(r * r + g * g + b * b);  // eq. 8
      if (len <= 0) return {0, 0, 0};
      return {r / len, g / len, b / len};
    }
    case SkinColorSpace::kNormalizedRgIntensity: {
      const double s = r + g + b;
      if (s <= 0) return {1.0 / 3, 1.0 / 3, 0};
      return {r / s, g / s, s / 765.0};
    }
    case SkinColorSpace::kYCrCb: {
      // OpenCV's BGR2YCrCb (BT.601, 8-bit offsets).
      const double y = 0.299 * r + 0.587 * g + 0.114 * b;
      const double cr = (r - y) * 0.713 + 128;
      const double cb = (b - y) * 0.564 + 128;
      return {y / 255, std::clamp(cr / 255, 0.0, 1.0), std::clamp(cb / 255, 0.0, 1.0)};
    }
    case SkinColorSpace::kRgb:
      return {r / 255, g / 255, b / 255};
  }
  return {0, 0, 0};
}

namespace {
int bucket_of(const std::array<int, 3>& bins, const std::array<double, 3>& c) {
  int idx = 0;
  for (int a = 0; a < 3; ++a) {
    const int i = std::clamp(static_cast<int>(c[a] * bins[a]), 0, bins[a] - 1);
    idx = idx * bins[a] + i;
  }
  return idx;
}
}  // namespace

int skin_bucket_index(const SkinModel& model, uint8_t b, uint8_t g, uint8_t r) {
  return bucket_of(model.bins, skin_color_coords(model.color_space, b, g, r));
}

std::vector<float> skin_bucket_scores(const SkinModel& model) {
  model.validate();
  const size_t n = static_cast<size_t>(model.bucket_count());
  std::vector<float> scores(n);
  if (model.decision == SkinDecision::kNonEmptyBucket) {
    for (size_t i = 0; i < n; ++i) scores[i] = model.skin_counts[i] > 0 ? 1.0f : -1.0f;
    return scores;
  }
  const std::vector<double> s = smooth(model.skin_counts, model.bins, model.smoothing_sigma);
  const std::vector<double> ns = smooth(model.nonskin_counts, model.bins, model.smoothing_sigma);
  double s_total = 0, ns_total = 0;
  for (size_t i = 0; i < n; ++i) {
    s_total += s[i];
    ns_total += ns[i];
  }
  const double alpha = model.pseudo_count;
  const double s_norm = s_total + alpha * static_cast<double>(n);
  const double ns_norm = ns_total + alpha * static_cast<double>(n);
  // Smoothing can leave buckets at exactly zero only when alpha = 0; a tiny floor keeps log finite.
  constexpr double kFloor = 1e-300;
  for (size_t i = 0; i < n; ++i) {
    const double ps = std::max((s[i] + alpha) / s_norm, kFloor);
    const double pn = std::max((ns[i] + alpha) / ns_norm, kFloor);
    scores[i] = static_cast<float>(std::log(ps) - std::log(pn));
  }
  return scores;
}

std::vector<float> skin_lut_scores(const SkinModel& model, int lut_bits) {
  require_option(lut_bits >= 5 && lut_bits <= 8, "lut_bits", std::to_string(lut_bits), "5..8");
  const std::vector<float> bucket_scores = skin_bucket_scores(model);
  const int levels = 1 << lut_bits;
  const double step = 256.0 / levels;
  std::vector<float> lut(static_cast<size_t>(levels) * levels * levels);
  size_t i = 0;
  for (int bq = 0; bq < levels; ++bq)
    for (int gq = 0; gq < levels; ++gq)
      for (int rq = 0; rq < levels; ++rq) {
        // Centre of the cell in 8-bit units; for 8 bits the cell is the colour itself.
        const double half = lut_bits == 8 ? 0.0 : (step - 1) / 2;
        const double b = bq * step + half, g = gq * step + half, r = rq * step + half;
        const bool gated = model.rule_gate && !skin_rule(static_cast<int>(std::lround(r)),
                                                         static_cast<int>(std::lround(g)),
                                                         static_cast<int>(std::lround(b)));
        lut[i++] = gated ? kRuleGatedScore
                         : bucket_scores[static_cast<size_t>(bucket_of(
                               model.bins, skin_color_coords(model.color_space, b, g, r)))];
      }
  return lut;
}

void write_skin_model(const SkinModel& model, const std::filesystem::path& path) {
  model.validate();
  const size_t n = static_cast<size_t>(model.bucket_count());
  int nonempty = 0;
  bool integral = true;
  for (size_t i = 0; i < n; ++i) {
    if (model.skin_counts[i] > 0 || model.nonskin_counts[i] > 0) ++nonempty;
    for (double c : {model.skin_counts[i], model.nonskin_counts[i]})
      if (c != std::floor(c) || c > kMaxIntCount) integral = false;
  }
  cv::Mat buckets(std::max(nonempty, 1), 3, integral ? CV_32S : CV_64F, cv::Scalar(0));
  int row = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!(model.skin_counts[i] > 0 || model.nonskin_counts[i] > 0)) continue;
    if (integral) {
      buckets.at<int>(row, 0) = static_cast<int>(i);
      buckets.at<int>(row, 1) = static_cast<int>(model.skin_counts[i]);
      buckets.at<int>(row, 2) = static_cast<int>(model.nonskin_counts[i]);
    } else {
      buckets.at<double>(row, 0) = static_cast<double>(i);
      buckets.at<double>(row, 1) = model.skin_counts[i];
      buckets.at<double>(row, 2) = model.nonskin_counts[i];
    }
    ++row;
  }
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    // FileStorage picks the format from the name; the temporary keeps the target's extension.
    cv::FileStorage fs(tmp.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) throw FileError(tmp, "cannot open for writing");
    fs << "format" << kFormatName;
    fs << "version" << SkinModel::kFormatVersion;
    fs << "description"
       << "headloc skin colour model: 3D colour histogram of skin and non-skin training pixels; "
          "see docs/skin.md";
    fs << "color_space" << to_string(model.color_space);
    fs << "bins"
       << "[" << model.bins[0] << model.bins[1] << model.bins[2] << "]";
    fs << "decision" << to_string(model.decision);
    fs << "threshold" << model.threshold;
    fs << "smoothing_sigma" << model.smoothing_sigma;
    fs << "pseudo_count" << model.pseudo_count;
    fs << "gray_world" << static_cast<int>(model.gray_world);
    fs << "rule_gate" << static_cast<int>(model.rule_gate);
    const SkinTrainingSummary& t = model.training;
    fs << "training"
       << "{";
    fs << "created" << t.created << "command" << t.command;
    fs << "photos" << t.photos << "validation_photos" << t.validation_photos;
    fs << "skipped_photos" << t.skipped_photos << "rects" << t.rects;
    fs << "augmentation" << t.augmentation << "threshold_rule" << t.threshold_rule;
    fs << "pixel_rows" << static_cast<double>(t.pixel_rows);
    fs << "skin_pixels" << t.skin_pixels << "nonskin_pixels" << t.nonskin_pixels;
    fs << "validation_tpr" << t.validation_tpr << "validation_fpr" << t.validation_fpr;
    fs << "validation_precision" << t.validation_precision;
    fs << "validation_f1" << t.validation_f1;
    fs << "}";
    fs << "nonempty_buckets" << nonempty;
    fs << "buckets" << buckets;  // rows: bucket index, skin count, non-skin count
    fs.release();
  });
}

SkinModel read_skin_model(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw FileError(path, "no such file (skin model expected)");
  cv::FileStorage fs;
  try {
    if (!fs.open(path.string(), cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML))
      throw FileError(path, "cannot be opened as a skin model (OpenCV YAML expected)");
  } catch (const cv::Exception& e) {
    throw FileError(path,
                    std::string("not a readable skin model (YAML parse error: ") + e.what() + ")");
  }
  try {
    const cv::FileNode root = fs.root();
    const cv::FileNode format = root["format"];
    if (format.empty() || !format.isString() || static_cast<std::string>(format) != kFormatName)
      throw FileError(
          path, std::string("not a headloc skin model (expected 'format: ") + kFormatName + "')");
    const int version = read_scalar<int>(root, path, "version");
    if (version > SkinModel::kFormatVersion)
      throw FileError(path, "skin model format version " + std::to_string(version) +
                                " is newer than this program reads (" +
                                std::to_string(SkinModel::kFormatVersion) +
                                "); use a newer headloc or retrain the model");
    if (version < 1)
      throw FileError(path, "version = " + std::to_string(version) + ": expected >= 1");
    SkinModel m;
    try {
      m.color_space = parse_skin_color_space(read_scalar<std::string>(root, path, "color_space"));
      m.decision = parse_skin_decision(read_scalar<std::string>(root, path, "decision"));
    } catch (const OptionError& e) {
      throw FileError(path, e.what());
    }
    const cv::FileNode bins = root["bins"];
    if (bins.empty() || !bins.isSeq() || bins.size() != 3)
      throw FileError(path, "key 'bins' must be a list of 3 integers");
    for (int i = 0; i < 3; ++i) {
      if (!bins[i].isInt()) throw FileError(path, "key 'bins' must be a list of 3 integers");
      m.bins[i] = static_cast<int>(bins[i]);
      if (m.bins[i] < kMinBins || m.bins[i] > kMaxBins)
        throw FileError(path, "bins[" + std::to_string(i) + "] = " + std::to_string(m.bins[i]) +
                                  ": expected " + std::to_string(kMinBins) + ".." +
                                  std::to_string(kMaxBins));
    }
    m.threshold = read_scalar<double>(root, path, "threshold");
    m.smoothing_sigma = read_scalar<double>(root, path, "smoothing_sigma");
    m.pseudo_count = read_scalar<double>(root, path, "pseudo_count");
    m.gray_world = read_scalar<int>(root, path, "gray_world") != 0;
    m.rule_gate = read_scalar<int>(root, path, "rule_gate") != 0;
    const cv::FileNode t = root["training"];
    if (t.empty() || !t.isMap()) throw FileError(path, "missing map 'training'");
    SkinTrainingSummary& s = m.training;
    s.created = read_scalar<std::string>(t, path, "created");
    s.command = read_scalar<std::string>(t, path, "command");
    s.photos = read_scalar<int>(t, path, "photos");
    s.validation_photos = read_scalar<int>(t, path, "validation_photos");
    s.skipped_photos = read_scalar<int>(t, path, "skipped_photos");
    s.rects = read_scalar<int>(t, path, "rects");
    if (version >= 2) {
      s.augmentation = read_scalar<std::string>(t, path, "augmentation");
      s.threshold_rule = read_scalar<std::string>(t, path, "threshold_rule");
    }
    s.pixel_rows = static_cast<int64_t>(read_scalar<double>(t, path, "pixel_rows"));
    s.skin_pixels = read_scalar<double>(t, path, "skin_pixels");
    s.nonskin_pixels = read_scalar<double>(t, path, "nonskin_pixels");
    s.validation_tpr = read_scalar<double>(t, path, "validation_tpr");
    s.validation_fpr = read_scalar<double>(t, path, "validation_fpr");
    s.validation_precision = read_scalar<double>(t, path, "validation_precision");
    s.validation_f1 = read_scalar<double>(t, path, "validation_f1");

    const int nonempty = read_scalar<int>(root, path, "nonempty_buckets");
    cv::Mat buckets;
    try {
      root["buckets"] >> buckets;
    } catch (const cv::Exception& e) {
      throw FileError(path, std::string("key 'buckets' is not a matrix: ") + e.what());
    }
    if (buckets.empty() || buckets.cols != 3 || buckets.channels() != 1)
      throw FileError(path, "key 'buckets' must be an N x 3 matrix (index, skin, non-skin)");
    if (nonempty < 0 || (nonempty > 0 && buckets.rows != nonempty) ||
        (nonempty == 0 && buckets.rows != 1))
      throw FileError(path, "nonempty_buckets = " + std::to_string(nonempty) +
                                " but 'buckets' has " + std::to_string(buckets.rows) + " rows");
    buckets.convertTo(buckets, CV_64F);
    const size_t n = static_cast<size_t>(m.bucket_count());
    m.skin_counts.assign(n, 0.0);
    m.nonskin_counts.assign(n, 0.0);
    std::vector<char> seen(n, 0);
    for (int r = 0; r < nonempty; ++r) {
      const double idx = buckets.at<double>(r, 0);
      if (!(idx >= 0) || idx >= static_cast<double>(n) || idx != std::floor(idx))
        throw FileError(path, "buckets row " + std::to_string(r) + ": index " + significant(idx) +
                                  " outside 0.." + std::to_string(n - 1));
      const size_t i = static_cast<size_t>(idx);
      if (seen[i])
        throw FileError(path, "buckets row " + std::to_string(r) + ": index " + std::to_string(i) +
                                  " given twice");
      seen[i] = 1;
      m.skin_counts[i] = buckets.at<double>(r, 1);
      m.nonskin_counts[i] = buckets.at<double>(r, 2);
    }
    try {
      m.validate();
    } catch (const Error& e) {
      throw FileError(path, e.what());
    }
    return m;
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("not a readable skin model: ") + e.what());
  }
}

}  // namespace headloc
