// Stereo calibration from chessboard views: Zhang's initial estimate per camera (OpenCV
// calibrateCamera), the left-to-right transform averaged over the views, then one joint
// Levenberg-Marquardt refinement (Ceres) of both cameras' intrinsics and distortion, every board
// pose and the left-to-right transform, with a robust (Huber) loss on each corner.
//
// Camera model (OpenCV's, pixels): x' = X/Z, y' = Y/Z, r^2 = x'^2 + y'^2,
//   x'' = x'(1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x'y' + p2 (r^2 + 2 x'^2),
//   y'' = y'(1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y'^2) + 2 p2 x'y',
//   u = fx x'' + cx, v = fy y'' + cy.
// Left camera: X_left = R_b X_board + t_b per view b. Right camera: X_right = R X_left + T.
// Stereo RMS: sqrt(sum over used views, both cameras, all corners of |reprojection error|^2 / N),
// N = 2 x corners x used views, the definition of cv::stereoCalibrate.
#pragma once

#include <array>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"

namespace headloc {

// Receives one line of progress ("solve round 1: 13 views, stereo rms 0.20 px"). The library never
// prints.
using ProgressFn = std::function<void(const std::string& line)>;

// One board seen by both cameras at the same time.
struct StereoView {
  long index = 0;                  // file number or capture count, for reports
  std::vector<cv::Point2f> left;   // corners in the left image, board_object_points order, px
  std::vector<cv::Point2f> right;  // same for the right image
};

struct StereoCalibrationOptions {
  // Which distortion terms the refinement estimates; a fixed term is held at 0.
  bool free_k1 = true, free_k2 = true, free_p1 = true, free_p2 = true, free_k3 = true;
  bool fix_principal_point = false;  // hold cx, cy at the image centre
  double robust_loss_px = 1.0;  // Huber scale on each corner's error, pixels, >= 0 (0: plain LS)
  bool drop_outliers = true;    // drop flagged views and solve again
  // A view is flagged when its RMS exceeds outlier_factor x the median view RMS and also
  // outlier_min_px (so a uniformly excellent set loses nothing). factor > 1, min >= 0 px.
  double outlier_factor = 1.5;
  double outlier_min_px = 0.15;
  int max_outlier_rounds = 3;       // solve-drop rounds, >= 1
  int min_views = 3;                // fewer usable views is an error, >= 3
  int max_iterations = 200;         // Levenberg-Marquardt iterations per solve, >= 1
  int num_threads = 1;              // Ceres threads, >= 1
  bool compute_uncertainty = true;  // parameter standard deviations from ceres::Covariance
  void validate() const;
};

// Error of one view under the final model (a dropped view's board pose is re-estimated with the
// final cameras held fixed, so its error is comparable with the others').
struct ViewError {
  long index = 0;
  double left_rms_px = 0, right_rms_px = 0, rms_px = 0;  // rms over both cameras
  double max_px = 0;  // largest single-corner error, either camera
  // rms of the initial per-camera fit (calibrateCamera: each camera with its own board pose);
  // a stereo rms far above it means the two images disagree (board moved, cameras not in sync).
  double mono_rms_px = 0;
  bool used = true;          // false: flagged as an outlier and dropped
  int dropped_in_round = 0;  // 1-based round in which it was dropped (0: kept)
  std::string reason;        // why it was dropped, empty when used
};

// One-sigma standard deviations (residual variance scaled), same units as the parameters.
struct CameraUncertainty {
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pixels
  std::array<double, 5> distortion{};     // k1 k2 p1 p2 k3
};
struct StereoUncertainty {
  CameraUncertainty left, right;
  cv::Vec3d rotation_rad{0, 0, 0};   // of the angle-axis of R
  cv::Vec3d translation_m{0, 0, 0};  // of T
  double baseline_m = 0;             // of |T|
};

struct StereoCalibrationResult {
  cv::Size image_size;
  cv::Matx33d K1, K2;
  cv::Mat D1, D2;     // 1x5: k1 k2 p1 p2 k3
  cv::Matx33d R;      // x_right = R x_left + T
  cv::Vec3d T;        // metres
  double rms_px = 0;  // stereo RMS over the used views
  double left_rms_px = 0, right_rms_px = 0;
  double initial_left_rms_px = 0, initial_right_rms_px = 0;  // calibrateCamera, all views
  std::vector<ViewError> views;                              // every input view, in input order
  std::vector<cv::Matx33d> board_rotations;  // left_from_board per used view (views order)
  std::vector<cv::Vec3d> board_translations;
  std::optional<StereoUncertainty> uncertainty;  // absent when the covariance is rank deficient
  int rounds = 0;                                // solves done (1 + rounds that dropped views)
  int iterations = 0;                            // LM iterations, all rounds
  double initial_ms = 0, refine_ms = 0, covariance_ms = 0, total_ms = 0;
  int used_view_count() const;
};

// Calibrates the rig. Every view must hold board.corner_count() corners on each side. Throws
// Error when fewer than options.min_views views are given or remain.
StereoCalibrationResult calibrate_stereo(const std::vector<StereoView>& views,
                                         const BoardSpec& board, cv::Size image_size,
                                         const StereoCalibrationOptions& options = {},
                                         const ProgressFn& progress = {});

}  // namespace headloc
