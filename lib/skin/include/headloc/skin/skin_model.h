// Skin colour model and per-pixel skin classifier.
//
// The model (stereo-color-face-localization.txt, II.C) is a 3D colour histogram of skin pixels,
// trained off-line from labelled photos. The seed normalises RGB by its length (eq. 8),
//   (R', G', B') = (R, G, B) / sqrt(R^2 + G^2 + B^2),
// buckets it 25^3 and calls a pixel skin when its bucket is non-empty; one dilation fills the
// holes. headloc keeps that rule (SkinDecision::kNonEmptyBucket) but also counts non-skin pixels
// and by default classifies by the likelihood ratio
//   score(c) = log P(c | skin) - log P(c | non-skin)  >  threshold
// with P estimated from (optionally Gaussian-smoothed) bucket counts plus a pseudo-count, and the
// threshold picked by the trainer on a validation split.
//
// Classification costs one table load per pixel: the classifier precomputes the decision for every
// quantised BGR colour (lut_bits per channel; 6 bits = 64^3 entries = 256 KiB of bytes).
//
// The alternative classifier (kinect-depth-skin-face-detection.txt, III.D) is the fixed rule
//   R > 95 AND G > 40 AND B > 20 AND max(R,G,B) - min(R,G,B) > 15 AND |R - G| > 15 AND R > G
//   AND R > B,
// optionally after Gray-World colour compensation (eq. 7): s_n = t_n / a_n, a_n the mean of
// channel n, t_n the mean of the three channel means (an achromatic average).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

// The space the histogram buckets live in. Every axis is mapped to [0, 1] before bucketing.
enum class SkinColorSpace {
  kNormalizedRgb,          // seed eq. 8: (R, G, B) / |RGB|, axes R', G', B' in [0, 1]
  kNormalizedRgIntensity,  // chromaticity plus intensity: r = R/(R+G+B), g = G/(R+G+B),
                           // I = (R+G+B)/765
  kYCrCb,                  // ITU-R BT.601 as OpenCV: Y, Cr, Cb, each / 255
  kRgb,                    // R, G, B / 255 (Jones & Rehg style)
};

// How a bucket becomes a decision.
enum class SkinDecision {
  kNonEmptyBucket,   // seed II.C: skin if any training skin pixel fell into the bucket
  kLikelihoodRatio,  // skin if log P(c|skin) - log P(c|non-skin) > threshold
};

// "normalized-rgb", "normalized-rg-intensity", "ycrcb", "rgb"; parse_* throws OptionError.
std::string to_string(SkinColorSpace space);
SkinColorSpace parse_skin_color_space(const std::string& text);
// "non-empty-bucket", "likelihood-ratio"; parse_* throws OptionError.
std::string to_string(SkinDecision decision);
SkinDecision parse_skin_decision(const std::string& text);

// What the model was trained on and how well it did on the held-back part (for the file's
// self-description; read back exactly).
struct SkinTrainingSummary {
  std::string created;        // ISO 8601 UTC time of training
  std::string command;        // the trainer's command line, as given
  int photos = 0;             // image+mask pairs used for training (after skips)
  int validation_photos = 0;  // pairs held back to choose the threshold
  int skipped_photos = 0;     // bad pairs skipped
  // Format 2: the training-time augmentation (describe(SkinAugmentation), "none") and the
  // threshold rule ("median-of-folds", "target-fpr 0.100", ...); "" in a format-1 file.
  std::string augmentation;
  std::string threshold_rule;
  int rects = 0;              // rectangles from --rects files
  int64_t pixel_rows = 0;     // rows from --pixels tables
  double skin_pixels = 0;     // training skin samples counted into the histogram (augmented too)
  double nonskin_pixels = 0;  // training non-skin samples counted
  // On the validation part, at the stored threshold (pixels pooled, no dilation); -1 if unknown.
  double validation_tpr = -1;
  double validation_fpr = -1;
  double validation_precision = -1;
  double validation_f1 = -1;
};

// The trained model. Histograms are dense, bins[0]*bins[1]*bins[2] buckets, index
// (i0 * bins[1] + i1) * bins[2] + i2 over the colour space's axes in the order listed above.
struct SkinModel {
  // Written into every file; newer files are refused, version 1 (no augmentation and threshold
  // rule in the training summary) is read.
  static constexpr int kFormatVersion = 2;

  SkinColorSpace color_space = SkinColorSpace::kNormalizedRgb;
  std::array<int, 3> bins = {25, 25, 25};  // buckets per axis, 2..256 each
  SkinDecision decision = SkinDecision::kLikelihoodRatio;
  double threshold = 0;        // log-likelihood-ratio threshold (natural log), kLikelihoodRatio
  double smoothing_sigma = 0;  // Gaussian sigma, buckets, applied to both histograms; 0 = none
  double pseudo_count = 0.5;   // added to every bucket before normalising; >= 0
  bool gray_world = false;     // trained on (and to be applied to) Gray-World-compensated colour
  // Also require the rule of kinect-depth-skin-face-detection.txt III.D (skin_rule) for skin: a
  // colour failing the rule scores kRuleGatedScore. The rule brings back the brightness that
  // normalised RGB (eq. 8) discards; see docs/skin.md for the measured effect.
  bool rule_gate = false;
  std::vector<double> skin_counts;     // raw (unsmoothed) skin sample counts per bucket
  std::vector<double> nonskin_counts;  // raw non-skin sample counts per bucket (may be all zero
                                       // for a skin-only model; then only kNonEmptyBucket works)
  SkinTrainingSummary training;

  int bucket_count() const { return bins[0] * bins[1] * bins[2]; }
  // Throws Error naming the bad field and value (bins range, histogram sizes, negative counts,
  // a likelihood-ratio model without non-skin counts, non-finite threshold).
  void validate() const;
};

// Reads a model written by write_skin_model. Throws FileError naming the file for a missing,
// unreadable, corrupt or foreign file, or one from a newer format version.
SkinModel read_skin_model(const std::filesystem::path& path);
// Validates and writes the model atomically (OpenCV FileStorage YAML; see docs/skin.md).
void write_skin_model(const SkinModel& model, const std::filesystem::path& path);

// The score of a colour that fails the rule gate (far below any useful threshold).
inline constexpr float kRuleGatedScore = -100.0f;

// The per-bucket log-likelihood ratio of a model (smoothing and pseudo-count applied),
// bucket_count() values. For kNonEmptyBucket models the value is +1 for non-empty, -1 for empty.
std::vector<float> skin_bucket_scores(const SkinModel& model);

// The colour space coordinates of one 8-bit colour, each in [0, 1] (axis order as listed in
// SkinColorSpace). Black maps to (0, 0, 0) in kNormalizedRgb and (1/3, 1/3, 0) in
// kNormalizedRgIntensity.
std::array<double, 3> skin_color_coords(SkinColorSpace space, double b, double g, double r);

// Maps one BGR colour to the model's bucket index (0..bucket_count()-1).
int skin_bucket_index(const SkinModel& model, uint8_t b, uint8_t g, uint8_t r);

// The score of every cell of a look-up table with lut_bits bits per channel (index
// (b_q << 2 lut_bits) | (g_q << lut_bits) | r_q, v_q = v >> (8 - lut_bits)), evaluated at the
// cell's centre colour (the rule gate too): the same numbers the classifier thresholds.
// lut_bits 5..8.
std::vector<float> skin_lut_scores(const SkinModel& model, int lut_bits);

enum class SkinMethod {
  kModel,  // the trained histogram model (its decision rule and threshold)
  kRule,   // the fixed rule of kinect-depth-skin-face-detection.txt III.D (the model is ignored)
};

enum class GrayWorldMode {
  kOff,         // use the colours as they are
  kEveryFrame,  // compute the eq. 7 factors from each frame passed to classify()
  kFromModel,   // kEveryFrame if the model was trained with gray_world, else kOff
};

struct SkinClassifierOptions {
  SkinMethod method = SkinMethod::kModel;
  bool dilate = false;    // the seed's one dilation of the mask (off: it costs F1 with the
                          // likelihood ratio, see docs/skin.md; on for the seed's rule)
  int dilation_size = 3;  // side of the square structuring element, pixels; odd, 3..31
  GrayWorldMode gray_world = GrayWorldMode::kFromModel;
  int lut_bits = 6;                 // bits per channel of the look-up table index; 5..8
                                    // (8 = exact, 16 MiB; 6 = 256 KiB, the default)
  bool override_threshold = false;  // use threshold below instead of the model's
  double threshold = 0;             // log-likelihood ratio, when override_threshold

  // Throws OptionError naming the field and the value.
  void validate() const;
};

// Gray-World gains (eq. 7) for B, G, R; {1, 1, 1} = no compensation.
struct ChannelGains {
  std::array<float, 3> bgr = {1.0f, 1.0f, 1.0f};
};
// s_n = t_n / a_n with t_n = (a_B + a_G + a_R) / 3; a channel mean below 1 grey level gives gain
// 1 (nothing to scale). bgr: 8-bit BGR.
ChannelGains gray_world_gains(const cv::Mat& bgr);

// Classifies pixels as skin. Built once from a model (the look-up table is computed in the
// constructor); classify() is const, thread-safe, and allocates nothing once mask is sized (the
// dilation works in place in the mask).
class SkinClassifier {
 public:
  // Throws OptionError for bad options and Error for an invalid model.
  SkinClassifier(const SkinModel& model, const SkinClassifierOptions& options = {});
  // The rule-based classifier alone (options.method must be kRule or is forced to it).
  static SkinClassifier rule_based(SkinClassifierOptions options = {});

  // bgr: 8-bit BGR (CV_8UC3), any size. mask: CV_8UC1 of the same size, 255 = skin, 0 = not;
  // (re)allocated only if its size or type differ. Gray-World per options (kEveryFrame computes
  // the gains from this frame). Throws Error for an empty or non-BGR image.
  void classify(const cv::Mat& bgr, cv::Mat& mask) const;
  // The same with caller-supplied gains (a video loop updates them at most once a second, as the
  // seed does, with gray_world_gains()); the options' gray_world mode is ignored.
  void classify(const cv::Mat& bgr, cv::Mat& mask, const ChannelGains& gains) const;
  // Classification without dilation into mask (used by evaluation and by classify()).
  void classify_pixels(const cv::Mat& bgr, cv::Mat& mask, const ChannelGains& gains) const;

  const SkinClassifierOptions& options() const { return options_; }
  // Whether classify() applies Gray-World compensation (resolved from the options and model).
  bool uses_gray_world() const { return use_gray_world_; }

 private:
  SkinClassifier() = default;
  SkinClassifierOptions options_;
  bool use_gray_world_ = false;
  std::vector<uint8_t> lut_;  // 2^(3*lut_bits) entries, 255 = skin; empty for kRule
};

// Dilates a CV_8UC1 0/255 mask in place with a size x size square (size odd, 3..31), exactly as
// cv::dilate with a rectangular kernel and the default border (pixels outside are ignored), but
// without allocating.
void dilate_mask_in_place(cv::Mat& mask, int size);

// The rule of kinect-depth-skin-face-detection.txt III.D for one pixel (reference version).
inline bool skin_rule(int r, int g, int b) {
  const int mx = r > g ? (r > b ? r : b) : (g > b ? g : b);
  const int mn = r < g ? (r < b ? r : b) : (g < b ? g : b);
  const int rg = r - g;
  return r > 95 && g > 40 && b > 20 && mx - mn > 15 && (rg > 15 || rg < -15) && r > g && r > b;
}

}  // namespace headloc
