// Training data for the skin model (photo + mask pairs, rectangles, UCI-style pixel tables), the
// trainer, and its evaluation on held-back photos.
//
// Evaluation counts pixels pooled over all held-back photos: TPR = TP / (TP + FN),
// FPR = FP / (FP + TN), precision = TP / (TP + FP), F1 = 2 TP / (2 TP + FP + FN).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/skin/skin_model.h"

namespace headloc {

// ---------------------------------------------------------------------------------------------
// Inputs

// A photo and its mask, paired by file stem: photo STEM.{jpg,jpeg,png,bmp,...}, mask STEM.png or
// STEM_gt.png; white = skin.
struct SkinPhotoPair {
  std::string stem;
  std::filesystem::path image;
  std::filesystem::path mask;
  int group = 0;  // index of the --images folder it came from (splits are drawn per folder)
};

struct SkinPairing {
  std::vector<SkinPhotoPair> pairs;             // sorted by group, then stem
  std::vector<std::filesystem::path> unpaired;  // photos without a mask
};

// Pairs every photo in image_dirs[i] with a mask from any of mask_dirs (the first folder holding
// one wins). Throws FileError if a folder does not exist or holds no photo.
SkinPairing pair_skin_photos(const std::vector<std::filesystem::path>& image_dirs,
                             const std::vector<std::filesystem::path>& mask_dirs);

// A loaded photo: bgr CV_8UC3, skin CV_8UC1 with 255 = skin, 0 = not.
struct SkinPhoto {
  std::string name;  // the stem
  int group = 0;
  cv::Mat bgr;
  cv::Mat skin;
};

struct SkinMaskOptions {
  // Share of mask pixels allowed to be neither black nor white (anti-aliased edges, JPEG noise):
  // values in (kBlackMax, kWhiteMin) or colour pixels whose channels differ by more than 32.
  // Such masks are thresholded at 128. 0..1.
  double max_grey_share = 0.01;
  void validate() const;
};

// Loads and checks one pair. Throws FileError naming the file when the photo or mask is
// unreadable, the sizes differ, the mask is not black and white, or it has no skin pixel.
SkinPhoto load_skin_photo(const SkinPhotoPair& pair, const SkinMaskOptions& options = {});

// A labelled rectangle of a photo (the seed's user-selected skin windows).
struct SkinRect {
  std::filesystem::path image;  // resolved against the rects file's folder
  cv::Rect rect;                // pixels
  bool skin = true;
  int line = 0;  // line in the rects file, for messages
};
// Rects file: one rectangle a line, `IMAGE X Y WIDTH HEIGHT [skin|nonskin]` (whitespace
// separated, label defaults to skin), '#' starts a comment, IMAGE relative to the file's folder.
// Throws FileError "<file>:<line>: ..." for malformed lines.
std::vector<SkinRect> read_skin_rects(const std::filesystem::path& path);
void write_skin_rects(const std::vector<SkinRect>& rects, const std::filesystem::path& path);

// UCI "Skin Segmentation" table: `B G R label` a line (tab, space or comma separated, CRLF
// allowed), label 1 = skin, 2 = non-skin, values 0..255.
struct SkinPixelTable {
  std::vector<cv::Vec3b> bgr;
  std::vector<uint8_t> skin;  // 1 = skin, 0 = non-skin
};
// Throws FileError "<file>:<line>: ..." for malformed rows or an empty table.
SkinPixelTable read_skin_pixel_table(const std::filesystem::path& path);
void write_skin_pixel_table(const SkinPixelTable& table, const std::filesystem::path& path);

// ---------------------------------------------------------------------------------------------
// Counting

// A photometric change of a training photo (augmentation), applied in linear light: the 8-bit
// value v of channel c (taken as gamma-2.2 encoded) becomes
//   v' = 255 * clamp(exposure * white_balance_bgr[c] * (v / 255)^(2.2 gamma), 0, 1)^(1 / 2.2)
// exposure < 1 is a dimmer cell or a shorter exposure, white_balance a camera whose white balance
// is off (a tinted light), gamma != 1 another tone curve.
struct SkinPhotometricChange {
  double exposure = 1;                               // linear gain, 0.01..10
  double gamma = 1;                                  // tone-curve exponent, 0.3..3
  std::array<double, 3> white_balance_bgr{1, 1, 1};  // linear gain per channel, 0.2..5
  void validate() const;                             // throws OptionError naming the field
};

// Training-time augmentation: each change is counted in addition to the photo itself, on every
// stride-th pixel in x and y (change i starts at x = i % stride, y = (i / stride) % stride), so
// the model learns skin and non-skin colours under other light as well as under the photos' own.
// Deterministic: no randomness is involved.
struct SkinAugmentation {
  std::vector<SkinPhotometricChange> changes;  // empty: no augmentation
  int stride = 2;                              // 1..16
  void validate() const;                       // throws OptionError naming the field
};
// The trainer's default (docs/skin.md): linear exposures 0.1, 0.3, 0.6, 1, 1.8 times three white
// balances (neutral; warm: B x0.75, R x1.25; cool: B x1.3, R x0.8), less the unchanged photo, plus
// gamma 0.8 and 1.25: 16 changes, stride 2.
SkinAugmentation default_skin_augmentation();
// "none" or e.g. "16 changes (exposure 0.1..1.8, ...), stride 2": the model file's record.
std::string describe(const SkinAugmentation& augmentation);
// The 8-bit table of one change for one channel (c: 0 = B, 1 = G, 2 = R).
std::array<uint8_t, 256> photometric_table(const SkinPhotometricChange& change, int c);
// The photo under a change (for evaluation under other light). bgr: 8-bit BGR.
cv::Mat apply_photometric_change(const cv::Mat& bgr, const SkinPhotometricChange& change);

// Accumulates skin and non-skin counts in a model's bucket space.
class SkinHistogram {
 public:
  SkinHistogram(SkinColorSpace space, const std::array<int, 3>& bins,
                SkinAugmentation augmentation = {});
  // Counts every pixel of bgr as skin where skin_mask is non-zero, else as non-skin; with
  // gray_world the photo's own eq. 7 gains are applied first. With augmentation, also every
  // stride-th pixel under each of its changes (after Gray-World).
  void add_photo(const cv::Mat& bgr, const cv::Mat& skin_mask, bool gray_world);
  // Counts every pixel of bgr inside rect with one label.
  void add_region(const cv::Mat& bgr, const cv::Rect& rect, bool skin, bool gray_world);
  void add_pixel(const cv::Vec3b& bgr, bool skin, double weight = 1);
  void add(const SkinHistogram& other);

  SkinColorSpace color_space() const { return space_; }
  const std::array<int, 3>& bins() const { return bins_; }
  const std::vector<double>& skin() const { return skin_; }
  const std::vector<double>& nonskin() const { return nonskin_; }
  double skin_total() const;
  double nonskin_total() const;

 private:
  void count_pixels(const cv::Mat& bgr, const cv::Mat& skin_mask,
                    const std::array<std::array<uint8_t, 256>, 3>& value, int stride, int x0,
                    int y0);
  SkinColorSpace space_;
  std::array<int, 3> bins_;
  SkinAugmentation augmentation_;
  std::vector<double> skin_, nonskin_;
};

// ---------------------------------------------------------------------------------------------
// Evaluation

struct SkinRates {
  double tp = 0, fp = 0, tn = 0, fn = 0;  // pixel counts
  double tpr() const { return tp + fn > 0 ? tp / (tp + fn) : 0; }
  double fpr() const { return fp + tn > 0 ? fp / (fp + tn) : 0; }
  double precision() const { return tp + fp > 0 ? tp / (tp + fp) : 0; }
  double f1() const { return 2 * tp + fp + fn > 0 ? 2 * tp / (2 * tp + fp + fn) : 0; }
  SkinRates& operator+=(const SkinRates& o);
};

struct SkinRocPoint {
  double threshold = 0;  // log-likelihood ratio; a pixel is skin when score > threshold
  SkinRates rates;
};

// Held-back pixels binned by look-up table cell, so that any model and threshold can be scored
// exactly as the classifier (without dilation) would classify them.
class SkinCellCounts {
 public:
  SkinCellCounts(int lut_bits, bool gray_world);
  void add_photo(const cv::Mat& bgr, const cv::Mat& skin_mask);
  int lut_bits() const { return lut_bits_; }
  bool gray_world() const { return gray_world_; }
  const std::vector<double>& skin() const { return skin_; }
  const std::vector<double>& nonskin() const { return nonskin_; }

 private:
  int lut_bits_;
  bool gray_world_;
  std::vector<double> skin_, nonskin_;
};

// Rates at one threshold of per-cell scores (score > threshold = skin).
SkinRates rates_at(const SkinCellCounts& counts, const std::vector<float>& cell_scores,
                   double threshold);
// The full ROC: one point per distinct score, thresholds descending (TPR, FPR rising).
std::vector<SkinRocPoint> roc_curve(const SkinCellCounts& counts,
                                    const std::vector<float>& cell_scores);
// The ROC point with the highest F1 (threshold between that score and the next lower one).
SkinRocPoint best_f1(const std::vector<SkinRocPoint>& roc);
// Area under the ROC curve (trapezoids, with (0,0) and (1,1) added).
double roc_auc(const std::vector<SkinRocPoint>& roc);

// Rates of a classifier's final masks (dilation included as configured) over photos.
SkinRates evaluate_classifier(const SkinClassifier& classifier,
                              const std::vector<const SkinPhoto*>& photos);

// ---------------------------------------------------------------------------------------------
// Training

enum class BadPairPolicy { kSkip, kStop };

// How the cross-validated threshold is chosen (threshold_folds >= 2).
enum class SkinThresholdRule {
  kPooledBestF1,   // the best F1 of all out-of-fold pixels pooled
  kMedianOfFolds,  // the median of each fold's own best-F1 threshold (robust to flat F1 curves)
  kTargetFpr,      // the lowest threshold whose pooled out-of-fold FPR is at most target_fpr
};

// "pooled", "median-of-folds", "target-fpr"; parse_* throws OptionError.
std::string to_string(SkinThresholdRule rule);
SkinThresholdRule parse_skin_threshold_rule(const std::string& text);

struct SkinTrainingOptions {
  SkinColorSpace color_space = SkinColorSpace::kNormalizedRgb;
  std::array<int, 3> bins = {16, 16, 16};  // buckets per axis, 2..256
  SkinDecision decision = SkinDecision::kLikelihoodRatio;
  double smoothing_sigma = 0.0;  // Gaussian sigma in buckets, 0..16 (0 = raw counts)
  double pseudo_count = 0.5;     // added to every bucket, >= 0
  bool gray_world = false;       // compensate each training photo (eq. 7) and store the flag
  bool rule_gate = false;        // skin also needs the rule-based test (SkinModel::rule_gate);
                                 // off by default since format 2: it rejects dim skin
  // Training-time augmentation of the photos and rectangles (default_skin_augmentation()).
  SkinAugmentation augmentation = default_skin_augmentation();
  double validation_share = 0.25;  // share of the photos of each --images folder held back to
                                   // choose the threshold, 0..0.9
  double test_share = 0.25;        // share of each folder held back for the report only, 0..0.9
                                   // (validation_share + test_share < 1)
  // Choose the threshold by cross-validation over the training and validation photos with this
  // many folds (validation_share then decides nothing: all of them train the model);
  // 0 = on the validation_share split alone. 0 or 2..50.
  int threshold_folds = 5;
  // Format 2's default: the threshold that calls at most target_fpr of the non-skin pixels of
  // photos it never saw skin (out-of-fold); chosen on the TRAIN renders, docs/skin.md.
  SkinThresholdRule threshold_rule = SkinThresholdRule::kTargetFpr;
  double target_fpr = 0.15;  // for kTargetFpr: false-positive rate on held-out photos, 0..1
  uint64_t seed = 1;         // for the split
  bool refit = true;         // after the threshold is chosen, add the validation photos' counts
  int lut_bits = 6;          // look-up table resolution the evaluation mimics, 5..7
  int dilation_size = 3;     // for the dilated evaluation, odd 3..31
  bool baselines = true;     // also score the seed's model and the rule-based classifier
  // Log-likelihood-ratio thresholds for the report's table (the model's own is added).
  std::vector<double> table_thresholds = {-4, -3, -2, -1, -0.5, 0, 0.5, 1, 1.5, 2, 3, 4};
  BadPairPolicy on_bad_pair = BadPairPolicy::kSkip;
  SkinMaskOptions mask;
  std::string command;  // recorded in the model's training summary

  // Throws OptionError naming the field and the value.
  void validate() const;
};

// The defaults above, named: the shipped model's settings.
SkinTrainingOptions default_skin_training_options();
// The seed's plain model: normalized RGB (eq. 8), 25^3 buckets, raw counts, no augmentation.
SkinTrainingOptions seed_skin_training_options();
// The defaults before the augmentation (models/skin_default.yml until 2026-12-23): normalized RGB
// 16^3, likelihood ratio AND the rule gate, no augmentation, threshold by median of folds.
SkinTrainingOptions rule_gated_skin_training_options();

struct SkinTrainingInput {
  std::vector<SkinPhotoPair> pairs;
  std::vector<SkinRect> rects;
  std::vector<SkinPixelTable> pixel_tables;
};

// One classifier's scores on the report split.
struct SkinMethodScore {
  std::string name;    // "default model", "seed rule (non-empty bucket)", ...
  std::string detail;  // colour space, bins, threshold ...
  SkinRates pixels;    // per-pixel decision (no dilation)
  SkinRates dilated;   // final masks with one dilation
  double auc = -1;     // ROC area for score-based methods, -1 otherwise
};

struct SkinProgress {
  std::string stage;  // "loading", "counting", "evaluating"
  int done = 0;
  int total = 0;
  std::string item;  // the photo being worked on
};
using SkinProgressFn = std::function<void(const SkinProgress&)>;

struct SkinTrainingResult {
  SkinModel model;
  std::vector<std::string> skipped;  // "<file>: <reason>" of every skipped pair
  std::vector<std::string> train_photos, validation_photos, test_photos;
  // The split the report is on: "test" if test_share > 0, else "validation" (the threshold was
  // chosen on it: optimistic).
  std::string report_split;
  std::vector<SkinMethodScore> scores;  // default model first, then the baselines
  std::vector<SkinRocPoint> roc;        // the trained model's ROC on the report split
  // The trained model's pixel rates on the report split at the options' table_thresholds and at
  // its own threshold, ascending.
  std::vector<SkinRocPoint> threshold_table;
  // The same on the validation data the threshold was chosen on (threshold_folds >= 2: the
  // pooled out-of-fold scores of the non-test photos).
  std::vector<SkinRocPoint> validation_table;
  std::vector<SkinRocPoint> seed_roc;  // the seed histogram's ROC (empty without baselines)
  SkinRates rule_point;                // rule-based classifier (no Gray-World), no dilation
  double load_ms = 0, count_ms = 0, evaluate_ms = 0, total_ms = 0;
};

// Loads the pairs (skipping or stopping on bad ones per options), splits them, counts, picks the
// threshold on the validation part and scores on the report split. Throws FileError for a bad
// pair under kStop, and Error when no usable training data is left.
SkinTrainingResult train_skin_model(const SkinTrainingInput& input,
                                    const SkinTrainingOptions& options,
                                    const SkinProgressFn& progress = {});

// K-fold cross-validation by photo: the photos of each --images folder are shuffled (seed) and
// dealt to the folds; for every fold the others are split into training and validation
// (validation_share) exactly as train_skin_model does, and the fold is scored. Rates are pooled
// over all folds (every photo is scored once, by a model that never saw it).
struct SkinCrossValidation {
  int folds = 0;
  std::vector<std::string> skipped;
  std::vector<SkinMethodScore> scores;  // as SkinTrainingResult::scores; auc = mean over folds
  std::vector<double> fold_f1;          // the trained model's per-pixel F1 in each fold
  std::vector<double> fold_thresholds;  // the threshold chosen in each fold
  std::vector<double> fold_oracle_f1;   // the best F1 any threshold would give on the fold
};
SkinCrossValidation cross_validate_skin_model(const SkinTrainingInput& input,
                                              const SkinTrainingOptions& options, int folds,
                                              const SkinProgressFn& progress = {});

// Draws ROC curves (FPR on x, TPR on y) with points marked, as a PNG-ready BGR image.
struct SkinRocCurve {
  std::string label;
  std::vector<SkinRocPoint> points;
  cv::Scalar color;
};
struct SkinRocMark {
  std::string label;
  SkinRates rates;
  cv::Scalar color;
};
cv::Mat draw_roc(const std::vector<SkinRocCurve>& curves, const std::vector<SkinRocMark>& marks,
                 int size_px = 640);

// Draws mask over photo: skin pixels tinted, mask outline drawn.
cv::Mat draw_skin_overlay(const cv::Mat& bgr, const cv::Mat& mask);

}  // namespace headloc
