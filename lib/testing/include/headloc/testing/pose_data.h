// Rendered head pose data (issue 13): one person per view, a mesh head (ICT FaceKit identities
// mixed with random weights, data/heads) at a known yaw, pitch and roll, 0.7 to 4 m in front of a
// rectified pair, through the webcam-like sensor effects (sensor_effects.h:
// realistic_sensor_effects), then the SAD disparity engine (the workcell settings of `headloc
// locate`), then the pose features (lib/pose) at the true head centre plus a locator-sized error.
//
// Geometry, so that the truth is exact in the DESIGN.md convention: the camera is level (no tilt)
// at the height of the head centre, the person stands at floor (x, y) facing the camera's foot
// when yaw is 0; the horizontal head-to-camera direction is then the forward axis of the
// reference frame. The body turns by part of the yaw, the head by the rest
// (SyntheticPerson::head_yaw_rad), and the head pitches and rolls by the rest:
// yaw = yaw_rad + head_yaw_rad, pitch = -head_pitch_rad, roll = head_roll_rad.
//
// A "person" is one mixed mesh with its skin tone, hair and headwear; person k of a data set
// mixes the data set's base identities with weights drawn from (seed, k). Splitting persons by
// the base identities they mix (TRAIN: identity000, identity001; TEST: identity002, identity003,
// as the workcell domains) keeps every evaluation face unseen in training.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/pose/pose_estimator.h"
#include "headloc/pose/pose_features.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace headloc {

struct PoseSceneOptions {
  double min_depth_m = 0.7, max_depth_m = 4.0;        // head centre depth; 0.5..6
  double max_yaw_deg = 90.0;                          // |yaw| <= this; 0..90
  double max_pitch_deg = 45.0;                        // 0..45
  double max_roll_deg = 30.0;                         // 0..45
  cv::Size image_size{352, 256};                      // pixels; each side 64..1024
  double min_focal_px = 440.0, max_focal_px = 520.0;  // > 0
  double min_baseline_m = 0.10, max_baseline_m = 0.14;
  double headwear_probability = 0.2;  // a cap or a hard hat; 0..1
  bool sensor_effects = true;         // realistic_sensor_effects (seeded per view)
  // The head centre given to the features is the truth plus N(0, sd) per axis (a locator's
  // error), metres; >= 0. Depth gets twice this.
  double center_error_m = 0.015;
  int threads = 2;  // render and disparity threads; 1..64
  // Each person mixes this many of the base identities, drawn per person (0: all of them).
  // With many base identities (e.g. 24 of ../shared/data/ict-facekit) mixing all at N(0, 0.8)
  // would make faces far from any real one; 0..the number of base identities.
  int identities_per_person = 0;
  void validate() const;
};

struct PoseView {
  SyntheticScene scene;                                   // left / right after the sensor effects
  cv::Vec3d angles_deg{0, 0, 0};                          // truth: yaw, pitch, roll
  cv::Vec3d center_true{0, 0, 0}, center_given{0, 0, 0};  // left rectified frame, metres
};

// View `view` of person `person` (persons mix `base_identities` of heads). Deterministic in
// (seed, person, view).
PoseView render_pose_view(const HeadLibrary& heads, const std::vector<int>& base_identities,
                          int person, int view, std::uint64_t seed,
                          const SyntheticTextures& textures, const PoseSceneOptions& options);

struct PoseDataOptions {
  PoseSceneOptions scene;
  std::vector<int> base_identities{0, 1};  // indices into HeadLibrary::identities
  int people = 24;                         // persons; >= 1
  int views_per_person = 40;               // >= 1
  std::uint64_t seed = 1;
  int first_person = 0;  // persons first_person .. first_person + people - 1
  // Features from the renderer's exact disparity (every pixel measured: an ideal depth camera,
  // as the seed's Kinect range images) instead of the SAD engine's; separates what the stereo
  // noise costs from what the method can do.
  bool ideal_depth = false;
  // Each view also gives its mirror image (left image, disparity and mask flipped left to
  // right, the principal point mirrored): yaw and roll change sign, pitch stays. Doubles the
  // training samples for the cost of the features only.
  bool mirror = false;
  // Each view also gives this many jittered copies (training data): its features at other head
  // centres, truth + N(0, jitter_sd_m) per axis (depth 2 jitter_sd_m), the distribution of the
  // locator's error that the given centre has too (PoseSceneOptions::center_error_m), each with
  // its mirror when mirror is on. Teaches the regressor that a shifted or scaled window is the
  // same pose; costs the features only. Samples of a view: given centre (and its mirror), then
  // the copies in order (each followed by its mirror). 0..16; jitter_sd_m 0..0.1.
  int jitter_copies = 0;
  double jitter_sd_m = 0.015;
  // Test-time shifts (evaluation data): after the given centre (and the jittered copies), the
  // features at the given centre moved by +-shift_m along x, then y, then +-2 shift_m in depth
  // (6 samples, marked jittered, each with its mirror when mirror is on), so that an evaluation
  // can average or choose among shifted windows as an estimator could at run time. 0: none;
  // 0..0.1.
  double test_shift_m = 0.0;
  void validate() const;
};

struct PoseDataSet {
  // samples[s]: the samples with feature_sets[s]; a view whose features failed in any set is
  // left out of all, so samples[s][i] are the same view for every s.
  std::vector<std::vector<PoseSample>> samples;
  int views = 0;    // rendered
  int dropped = 0;  // left out (no features: too little measured depth)
  double seconds = 0.0;
};

// Renders the views and computes the features for each set. progress (optional) is called
// with a line every 50 views; on_view (optional) sees each view with its disparity (CV_32FC1,
// measured pixels only, +inf elsewhere), e.g. to save a few for inspection.
PoseDataSet make_pose_data(
    const HeadLibrary& heads, const SyntheticTextures& textures, const PoseDataOptions& options,
    const std::vector<PoseFeatureOptions>& feature_sets,
    const std::function<void(const std::string&)>& progress = {},
    const std::function<void(const PoseView&, const cv::Mat& measured_disparity)>& on_view = {});

// A list of identity indices as typed on a command line: "0,1,4-25" (ranges inclusive).
// Throws OptionError naming option for anything else (empty items, a range backwards, negative).
std::vector<int> parse_identity_list(const std::string& text, const std::string& option);

// Sample sets (PoseDataSet::samples) to a file and back (OpenCV FileStorage, e.g. .yml.gz;
// `format: headloc-pose-samples`, `version: 3`; 1 and 2 are read too), so that evaluations can
// rerun the learning without rendering again. Version 3 keeps PoseSample::jittered (so a model
// trained from a file fits its PCA without the copies, as headloc-train-pose does).
// read_pose_samples throws FileError naming the file for an unreadable file, another format, or
// inconsistent sizes.
void write_pose_samples(const std::filesystem::path& path,
                        const std::vector<std::vector<PoseSample>>& sets);
std::vector<std::vector<PoseSample>> read_pose_samples(const std::filesystem::path& path);

// Errors of a model on samples (e.g. held-back identities), in groups: all, by distance (the
// nearest of 1, 2, 3, 4 m: 0.7-1.5, 1.5-2.5, 2.5-3.5, 3.5-4.5 m), by |true yaw| band (0-30, 30-60,
// 60-90 deg), and the samples whose min_confidence() is at least 0.8 ("confident").
struct PoseErrorRow {
  std::string group;
  int n = 0;
  cv::Vec3d mean_abs_deg{0, 0, 0}, sd_abs_deg{0, 0, 0};  // of |error|, yaw pitch roll
  cv::Vec3d within_deg{0, 0, 0};  // share with |error| < kPoseWithinDeg, per angle
  double pose_within = 0.0;       // share with yaw AND pitch within (the seed's "accuracy")
  double mean_confidence = 0.0;   // mean min_confidence()
};
std::vector<PoseErrorRow> pose_error_table(const PoseModel& model,
                                           const std::vector<PoseSample>& samples);
// The same from given estimates (estimates[i] of samples[i], e.g. combined over shifted windows).
std::vector<PoseErrorRow> pose_error_table(const std::vector<PoseSample>& samples,
                                           const std::vector<PoseEstimate>& estimates);
// The run-time estimator (PoseEstimator, lib/pose) on rendered views: each view of `data`
// (mirror, jitter and test shifts are not used) is rendered and its given head centre handed to
// the estimator, once with the window alignment and the mirror mean off and once with the
// estimator's defaults (alignment on, PoseEstimatorOptions::align; the mirror mean on for network
// models), min_measured_share 0 as the sample tables. views[i]
// is the truth of the i-th view with an estimate (depth_m the estimate's, window_offset_m the
// given centre's offset from the true one), first[i] and
// aligned[i] its two estimates. variants (optional): more estimator options scored on the same
// views (min_measured_share is set to 0), variant_estimates[v][i] the estimate of variants[v] (the
// first window's where that variant gives none).
struct PoseViewScores {
  std::vector<PoseSample> views;
  std::vector<PoseEstimate> first, aligned;
  std::vector<std::vector<PoseEstimate>> variant_estimates;
  int rendered = 0;
};
PoseViewScores score_pose_views(const PoseModel& model, const HeadLibrary& heads,
                                const SyntheticTextures& textures, PoseDataOptions data,
                                const std::function<void(const std::string&)>& progress = {},
                                std::vector<PoseEstimatorOptions> variants = {});

// A fixed-width text table of the rows (one line each, with a header).
std::string format_pose_error_table(const std::vector<PoseErrorRow>& rows);

}  // namespace headloc
