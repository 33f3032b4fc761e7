// The moved-camera check (`rig_moved`): does the rig still match its calibration?
//
// A camera bumped about its centre by a small rotation w (radians; x right, y down, z forward)
// moves every point of its image by the homography K R(w) K^-1. In rectified pixels centred on the
// principal point (u = x / f, v = y / f), the vertical displacement is, to first order,
//     dy = f * (-w_x * (1 + v^2) + w_y * u * v + w_z * u)
// and the horizontal one, which adds to the disparity, is
//     dx = f * ( w_y * (1 + u^2) - w_x * u * v - w_z * v).
// So a pitch (w_x) or roll (w_z) of either camera shows as a vertical offset or a vertical slope
// between the rectified images (a calibrated pair has dy = 0 on every row), and a yaw (w_y) as a
// shift of every disparity of the static cell against the learned background. Two pieces of
// evidence, each cheap:
//  (a) Features: FAST corners (those OpenCV ORB keeps at one pyramid level) with upright BRIEF
//      descriptors (upright_descriptors; or ORB's rotated ones) in
//      both raw images; only the keypoints are rectified (cv::undistortPoints with the rig's K, D,
//      R, P), not the images. Each left keypoint is matched to the nearest right descriptor among
//      those in the epipolar search band (|dy| <= search_dy_px, -2 <= dx <= max_disparity_px),
//      kept only if the second-nearest is clearly worse (ratio test). A robust fit (median start,
//      then least squares on the inliers within 3 MAD, three rounds) of
//          dy = a + b * (x - cx) + c * (y - cy)
//      gives the vertical misalignment at the worst image corner, |a| + |b| W/2 + |c| H/2 (px).
//      With a background, the mode of the matches' disparity (x_left - x_right) minus the
//      background disparity at the left keypoint is a second, horizontal measure: a yaw that
//      pushes the far cell below disparity 0 or out of the engine's range leaves the dense
//      disparity without a mode, the matches keep one.
//  (b) Background: on the presence model's sampling grid, the live disparity minus the learned
//      background where both are known. The static part of the cell is the mode of these
//      differences (people and moved objects are nearer, so they spread to one side): the offset
//      is the mean difference within +-mode_half_width_px of the histogram peak, the support the
//      share of compared points there.
// A frame is suspect if (a) is above max_vertical_px or its offset above max_feature_offset_px, or
// (b) is above max_offset_px with enough
// support. rig_moved is raised when at least raise_k of the last raise_n verdicts of either kind
// were suspect (the feature check runs on every feature_every-th frame, so its raise_n runs span
// feature_every * raise_n <= 30 frames; the background check runs on every frame), and
// cleared only after clear_frames evaluated frames in a row with no suspicion (then the state
// machine's restart interlock still needs a reset). A frame without enough matches or background
// support gives no evidence either way: it is neither suspect nor clean.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/safety_state.h"

namespace headloc {

struct RigCheckOptions {
  bool enabled = true;      // false: no rig_moved check at all
  int feature_every = 3;    // run the feature check (a) on every Nth frame, [1, 30 / raise_n]
  int max_features = 400;   // FAST corners kept per image, [20, 5000]
  int fast_threshold = 20;  // FAST corner threshold, grey levels, [1, 255]
  // Look for the corners with a higher FAST threshold first (three quarters of the way to the
  // lowest score kept on the previous run), falling back to fast_threshold when that finds fewer
  // than max_features: the same corners (rig_check.cc detect_orb), fewer scored. false: at
  // fast_threshold only (the reference the tests compare against).
  bool adaptive_fast = true;
  // Descriptors: true (since 2026-12-24 16:00), an upright BRIEF of 256 fixed point pairs on the
  // Gaussian-blurred grey image (rig_check.cc; the same FAST corners as ORB's, no orientation: a
  // bump of a few degrees does not need rotation invariance); false: OpenCV ORB's rotated BRIEF
  // (detectAndCompute, the check as it was, kept as the reference of the evidence).
  bool upright_descriptors = true;
  double ratio = 0.8;                // nearest / second-nearest descriptor distance, (0, 1]
  int max_descriptor_distance = 64;  // Hamming distance of an accepted match, bits, [1, 256]
  double max_disparity_px = 128;     // epipolar band: -2 <= dx <= this, px, > 0
  double search_dy_px = 32;          // epipolar band: |dy| <= this, px, (0, 200]
  int min_matches = 25;              // inliers needed for a verdict of (a), [6, 5000]
  double max_vertical_px = 0.9;      // fitted vertical misalignment at a corner above this =
                                     // suspect, px, > 0
  double max_offset_px = 0.6;        // |background disparity offset| above this = suspect, px, > 0
  double offset_window_px = 12;      // differences beyond +-this are not compared, px, > max_offset
  double mode_half_width_px = 0.35;  // half width of the mode window, px, (0, offset_window_px)
  // |match disparity - background| mode above this = suspect, px, (0, search_dy_px)
  double max_feature_offset_px = 1.0;
  double feature_half_width_px = 0.75;  // its mode window (corners are on whole pixels), px
  double min_support = 0.25;        // share of compared points in the mode for a verdict, (0, 1]
  int min_background_points = 200;  // compared points needed for a verdict of (b), >= 1
  int raise_k = 5;   // suspect verdicts among the last raise_n of one kind that raise, [1, n]
  int raise_n = 10;  // window of verdicts, [1, 30] (feature runs: feature_every * n <= 30 frames)
  int clear_frames = 90;  // clean frames in a row that clear a raised fault, [1, 10000]
  void validate() const;
};

// What one frame showed (for the fault detail, logs and tests).
struct RigCheckResult {
  bool features_run = false;  // the feature check ran on this frame
  int fast_retries = 0;       // images of that run detected again at fast_threshold (adaptive_fast)
  int matches = 0;            // matched keypoints in the band (features_run)
  int inliers = 0;            // of those, inliers of the fit
  std::optional<double> vertical_px;  // fitted misalignment at the worst corner (verdict of a)
  double dy_offset_px = 0;            // a of the fit: vertical offset at the principal point
  double dy_slope = 0;                // b of the fit: px of dy per px of x (a roll of b radians)
  double median_abs_dy_px = 0;        // median |dy| of the matches
  int feature_compared = 0;           // matches with a known background disparity
  std::optional<double> feature_offset_px;  // their disparity's offset from the background
  double feature_support = 0;               // share of feature_compared in its mode
  int background_points = 0;                // compared points of (b)
  std::optional<double> offset_px;          // background disparity offset (verdict of b)
  double support = 0;                       // share of compared points in the mode
  bool suspect = false;                     // this frame's evidence says moved
  bool raised = false;                      // rig_moved is active after this frame
  double time_ms = 0;                       // this frame's cost
};
std::ostream& operator<<(std::ostream& os, const RigCheckResult& r);

class RigCheck {
 public:
  // rig: the calibration the images should match (K, D, R, P of each camera, image size).
  RigCheck(const Rig& rig, RigCheckOptions options = {});

  // One frame: left and right are the raw camera images (8-bit BGR or grey), disparity the
  // pipeline's left rectified disparity (CV_32F, may be empty), background the learned empty cell
  // (nullptr: no evidence (b)). Returns the rig_moved fault while it is active.
  std::optional<Fault> update(const cv::Mat& left, const cv::Mat& right, const cv::Mat& disparity,
                              const BackgroundModel* background);

  // Evidence (b) alone, on one disparity map: offset and support (exposed for tests).
  void background_evidence(const cv::Mat& disparity, const BackgroundModel& background,
                           RigCheckResult& result) const;
  // Evidence (a) alone, on one pair of raw images (background: also the matches' disparity
  // offset, may be nullptr).
  void feature_evidence(const cv::Mat& left, const cv::Mat& right,
                        const BackgroundModel* background, RigCheckResult& result) const;
  // The same with the FAST thresholds to start from (per image; 0: fast_threshold), set on
  // return to the next run's (options().adaptive_fast).
  void feature_evidence(const cv::Mat& left, const cv::Mat& right,
                        const BackgroundModel* background, RigCheckResult& result,
                        std::array<int, 2>& fast_start) const;

  bool raised() const { return raised_; }
  const RigCheckResult& last() const { return last_; }
  const RigCheckOptions& options() const { return options_; }
  // The FAST thresholds the next feature run starts from, left and right (0: fast_threshold).
  const std::array<int, 2>& fast_start() const { return fast_start_; }

 private:
  std::string detail() const;

  Rig rig_;
  RigCheckOptions options_;
  std::deque<char> feature_window_;     // suspect flags of the last raise_n feature runs
  std::deque<char> background_window_;  // and of the last raise_n background verdicts
  RigCheckResult last_features_;        // the latest feature run
  std::uint64_t frames_ = 0;
  std::array<int, 2> fast_start_ = {0, 0};    // the FAST threshold to start from, per image
  std::optional<bool> last_feature_suspect_;  // (a)'s latest verdict, held between its runs
  int clean_run_ = 0;
  bool raised_ = false;
  RigCheckResult last_;
  RigCheckResult evidence_;  // the frame that raised the fault (for the detail)
};

// The feature check's kernels, exposed for tests (rig_check_test.cc).
namespace rig_detail {
constexpr int kEdge = 31;    // px: corners nearer an image edge are dropped (ORB's edgeThreshold)
constexpr int kPairs = 256;  // point pairs of the upright descriptor: 32 bytes, as ORB's
// The point pairs (dx0, dy0, dx1, dy1), each coordinate in [-15, 15], from a fixed generator.
const std::array<std::array<std::int8_t, 4>, kPairs>& upright_pattern();
// FAST corners as ORB (one level, FAST_SCORE) keeps them: non-maximum suppression, none within
// kEdge of an edge, the max_features best with their ties (cv::KeyPointsFilter).
void fast_corners(const cv::Mat& grey, int max_features, int threshold,
                  std::vector<cv::KeyPoint>& keypoints);
// The blurred image the descriptors compare (7x7 Gaussian, sigma 2, as ORB's), blurred only more
// than kBlurMargin px from an edge (0 outside: no patch of a corner reaches there).
constexpr int kBlurMargin = kEdge - 15 - 4;
void descriptor_blur(const cv::Mat& grey, cv::Mat& blurred);
// One 32-byte row per keypoint: bit i of the descriptor is blurred(p + a_i) < blurred(p + b_i).
// The kernel (row offsets precomputed once per image) and its plain reference (cv::Mat::at).
void upright_descriptors(const cv::Mat& blurred, const std::vector<cv::KeyPoint>& keypoints,
                         cv::Mat& descriptors);
void upright_descriptors_reference(const cv::Mat& blurred,
                                   const std::vector<cv::KeyPoint>& keypoints,
                                   cv::Mat& descriptors);
}  // namespace rig_detail

}  // namespace headloc
