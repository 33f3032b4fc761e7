// The learned head decision (issue 11 item 3): one calibrated probability from the measurements of
// a candidate, replacing the chain of hand-set cuts of head_locator.h step 9 (side fill, above
// fill, below fill, level share, relief, width, score terms), which stays as the reference path
// (HeadDecision::kHandCuts).
//
// Model: logistic regression on standardised features x_i = (f_i - mean_i) / scale_i, boosted by
// regression trees on the raw features f (gradient boosting of the logistic loss, started from the
// regression's logit: they add the interactions a linear logit cannot express),
//     z = bias + sum_i w_i x_i + sum_t tree_t(f),    p = 1 / (1 + exp(-(platt_a z + platt_b))),
// where (platt_a, platt_b) is Platt scaling fitted on held-out training frames, so that p is a
// calibrated probability that the candidate's centre lies within 10 cm of a true head centre.
// A candidate is a head when p >= threshold; the threshold is chosen on held-out training frames
// as the lowest one whose replayed decisions give at most target_false_heads_per_frame false
// heads per frame (replay_verifier: candidates in score order, accepted heads suppress as in
// HeadLocator::locate).
//
// File (OpenCV FileStorage YAML, docs/file-formats.md "Head verifier"): format
// "headloc-head-verifier", format_version, the feature names in order (a reader refuses a file
// whose list differs from head_verifier_feature_names()), mean, scale, weights, bias, platt_a,
// platt_b, threshold, target_false_heads_per_frame and a provenance map (command, seeds, skin
// model, sample counts, validation figures). The shipped models/head_verifier.yml is compiled
// into the library (shipped_head_verifier()) and is the locator's default.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "headloc/head/head_locator.h"

namespace headloc {

// A regression tree: node k splits on feature[k] (f <= threshold[k]: left[k], else right[k]) or,
// with feature[k] = -1, is a leaf adding value[k] to the logit. Node 0 is the root.
struct VerifierTree {
  std::vector<int> feature, left, right;
  std::vector<double> threshold, value;
  double evaluate(const std::vector<double>& f) const;
};

struct HeadVerifier {
  // Format 2: the 81 features of head_verifier_feature_names() (the 21 of format 1, then the 60
  // depth-shape cells). A format 1 file (the first 21 features) is still read and evaluated.
  // Format 3 (kFormatVersion): either feature list, with thresholds per depth band (below); a
  // model without bands is written as format 1 or 2, as before.
  static constexpr int kFormatVersion = 3;
  static constexpr size_t kFormat1Features = 21;
  std::vector<double> mean, scale, weights;  // one per feature used, head_verifier_feature_names
                                             // order: all of them, or the first kFormat1Features
  double bias = 0;
  std::vector<VerifierTree> trees;  // boosting on top of the regression (may be empty)
  double platt_a = 1, platt_b = 0;  // calibration of the logit
  double logit(const std::vector<double>& features) const;  // z, before calibration
  double threshold = 0.5;                                   // p of a head at least this; 0..1
  // Distance-banded thresholds (format 3; empty: `threshold` for every candidate). Band k holds
  // the candidates whose centre depth (HeadDetection::center_left[2], m) is below
  // band_upper_depth_m[k] and not below band_upper_depth_m[k-1]; the last band everything
  // farther. band_upper_depth_m ascending, > 0, one fewer than band_thresholds (each 0..1).
  // `threshold` stays the single threshold the model was chosen with (what a caller gets that
  // asks for one, e.g. HeadLocatorOptions::verifier_threshold overrides both).
  std::vector<double> band_upper_depth_m;
  std::vector<double> band_thresholds;
  // The threshold of a candidate at depth_m: its band's, or `threshold` without bands or when
  // depth_m is not finite.
  double threshold_at(double depth_m) const;
  bool banded() const { return !band_thresholds.empty(); }
  double target_false_heads_per_frame = 0.02;     // what the threshold was chosen for
  std::map<std::string, std::string> provenance;  // how it was trained (free text values)

  // The calibrated probability of a feature vector (head_verifier_features) or a detection.
  double probability(const std::vector<double>& features) const;
  double probability(const HeadDetection& head) const;
  // An upper bound of probability() over every outcome of the photometric relief fit: the
  // features (head_verifier_features) as given, except relief_cm, relief_t and photometric, which
  // range over all the values head_verifier_features can give them (-50..50 cm, -10..40, 0/1:
  // any fit, and its failure, which leaves the block-matching relief there). The linear part's
  // largest value plus each tree's largest reachable leaf, plus kBoundSlack for rounding. When
  // it is below the threshold, no fit can make the candidate a head, so the locator may skip the
  // fit (HeadLocatorOptions::skip_futile_measurements) with the same verdict.
  static constexpr double kBoundSlack = 1e-9;
  double max_probability_over_photometric(const std::vector<double>& features) const;
  // The same bound with also the features of measure_head_rest (head_stages.h) free: level_share
  // (0..1) and the depth-shape cells (shape_dz -1..1 or 2 for no sample, shape_measured 0..1),
  // so that a candidate can be rejected before they are measured.
  double max_probability_over_deferred(const std::vector<double>& features) const;
  // The bound for each feature i anywhere in [lo[i], hi[i]] (both are scratch: restored on
  // return).
  double max_probability_within(std::vector<double>& lo, std::vector<double>& hi) const;
  // Throws Error naming the field: sizes, finite values, scale > 0, threshold in 0..1.
  void validate() const;
};

// The features, in the model's order (names as in the file): the 21 scalar measurements, then
// shape_dz_rRcC (HeadDetection::shape_dz of cell row R, column C; 2 where the cell has no measured
// sample: beyond the clamped range, so a tree can split it off) and shape_measured_rRcC.
const std::vector<std::string>& head_verifier_feature_names();
// The feature vector of a measured candidate (non-finite measurements become 0).
std::vector<double> head_verifier_features(const HeadDetection& head);

// File I/O. read_* throws FileError (missing file, not YAML, missing or malformed key, another
// format version, a feature list other than format 1's or 2's, bad values, depth bands outside
// format 3 or malformed ones) naming the path and the key.
HeadVerifier read_head_verifier(const std::filesystem::path& path);
HeadVerifier parse_head_verifier(const std::string& yaml, const std::filesystem::path& source);
std::string head_verifier_yaml(const HeadVerifier& model);  // what write_head_verifier writes
void write_head_verifier(const std::filesystem::path& path, const HeadVerifier& model);

// The model compiled in from models/head_verifier.yml (parsed once; immutable), or nullptr when
// the build had none.
std::shared_ptr<const HeadVerifier> shipped_head_verifier();

// ---- Training ---------------------------------------------------------------------------------

// One measured candidate of a training frame (HeadLocatorResult::rejected of a kMeasureOnly run,
// in verification order) with its truth.
struct VerifierCandidate {
  HeadDetection head;
  int truth = -1;           // the true head within 10 cm of its centre, -1 none
  bool near_truth = false;  // within 25 cm of a true head (neither a clear head nor a clear miss:
                            // left out of the fit, counted as a false head when accepted)
};

struct VerifierFrame {
  std::vector<VerifierCandidate> candidates;  // in verification order (score, best first)
  std::vector<int> required;                  // the true heads that must be found (visible)
  std::vector<double> required_depth_m;  // their centres' depths (m), for the bands; may be empty
};

struct VerifierTrainingOptions {
  double l2 = 1.0;          // ridge on the standardised weights (not the bias); >= 0
  int max_iterations = 50;  // Newton steps; 1..1000
  double target_false_heads_per_frame = 0.02;  // the threshold's budget; >= 0
  double threshold_step = 0.005;               // thresholds tried: step, 2 step, ... < 1; (0, 0.5]
  int trees = 150;                             // boosting rounds after the regression; 0..10000
  int tree_depth = 3;                          // 1..8
  double shrinkage = 0.1;                      // each tree's leaves times this; (0, 1]
  double tree_l2 = 1.0;                        // ridge on the leaf values; >= 0
  int min_leaf_samples = 10;                   // >= 1
  // Sort the samples by each feature once for all trees (false: at every node, the plain
  // reference; both give the same trees, bit for bit).
  bool presort = true;
  // How many of head_verifier_feature_names() the model reads: 0 all (format 2), or
  // HeadVerifier::kFormat1Features (the 21 scalar measurements: a format 1 model).
  size_t features = 0;
  // Features the model may not use (names of head_verifier_feature_names()): their weight is 0
  // and no tree splits on them, so p does not depend on them (e.g. the appearance-dependent ones:
  // skin share, relief significance). The file keeps their mean and scale (same format).
  std::vector<std::string> excluded;
  void validate() const;
};

struct VerifierReplay {
  int frames = 0, required = 0, found = 0, accepted = 0, false_heads = 0;
  double false_heads_per_frame() const { return frames ? double(false_heads) / frames : 0.0; }
  double found_share() const { return required ? double(found) / required : 0.0; }
};

struct VerifierTrainingSummary {
  int positives = 0, negatives = 0, left_out = 0;  // fit samples (left out: 10-25 cm)
  int iterations = 0;
  VerifierReplay validation;  // at the chosen threshold
};

// Fits the regression on fit frames, Platt scaling and the threshold on validation frames
// (disjoint seeds). Deterministic: the same frames give the same model, bit for bit. Throws Error
// when a set has no positive or no negative sample.
HeadVerifier train_head_verifier(const std::vector<VerifierFrame>& fit,
                                 const std::vector<VerifierFrame>& validation,
                                 const VerifierTrainingOptions& options,
                                 VerifierTrainingSummary* summary = nullptr);

// The locator's decisions on recorded frames for a model and threshold: per frame, candidates in
// order; one overlapping an accepted head (overlaps_kept, inside_an_accepted_head) is skipped,
// else accepted when p >= threshold; an accepted one is found when it is within 10 cm of a true
// head not yet found, else a false head.
VerifierReplay replay_verifier(const std::vector<VerifierFrame>& frames, const HeadVerifier& model,
                               double threshold, const HeadLocatorOptions& options);
// The same with thresholds per depth band (HeadVerifier::band_upper_depth_m, band_thresholds:
// the model's own when `thresholds` is null), as the locator decides with a banded model. `bands`
// (when not null) gets one replay per band: required and found by the true head's depth
// (VerifierFrame::required_depth_m; none counted without it), accepted and false heads by the
// candidate's.
VerifierReplay replay_verifier_banded(const std::vector<VerifierFrame>& frames,
                                      const HeadVerifier& model, const HeadLocatorOptions& options,
                                      const std::vector<double>* thresholds = nullptr,
                                      std::vector<VerifierReplay>* bands = nullptr);

// Distance-banded thresholds for a trained model (its trees and calibration unchanged).
struct BandThresholdOptions {
  std::vector<double> band_upper_depth_m = {1.5, 2.5, 3.5};  // the bands' edges, m; ascending
  double target_false_heads_per_frame = 0.02;                // the budget; >= 0
  double threshold_step = 0.005;  // the grid: step, 2 step, ...; (0, 0.5]
  void validate() const;
};
// The greedy allocation of the false-head budget over the bands on (validation) frames: every
// band starts at 1 (accepting nothing); each step lowers one band's threshold to a lower grid
// value, the move (over every band and every lower value) that gains the most found heads per
// false head added (a move adding none first, then the most heads, then the smallest move),
// among the moves that keep the replay (replay_verifier_banded, suppression included) within the
// budget; it stops when no such move finds more heads. Deterministic. Returns the thresholds, one
// per band.
std::vector<double> allocate_band_thresholds(const std::vector<VerifierFrame>& frames,
                                             const HeadVerifier& model,
                                             const BandThresholdOptions& options,
                                             const HeadLocatorOptions& locator_options,
                                             VerifierReplay* replay = nullptr);
// The threshold check per band: while the replay of `frames` exceeds the budget, raises one band's
// threshold to a higher grid value (at most 1), the move that removes the most false heads per
// found head lost (a move losing none first, then the most false heads removed, then the smallest
// move). Returns the raised thresholds (unchanged when the budget already holds).
std::vector<double> raise_band_thresholds(const std::vector<VerifierFrame>& frames,
                                          const HeadVerifier& model, std::vector<double> thresholds,
                                          const BandThresholdOptions& options,
                                          const HeadLocatorOptions& locator_options,
                                          VerifierReplay* replay = nullptr);

}  // namespace headloc
