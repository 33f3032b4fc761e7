// Rectification of a calibrated stereo pair: R1, R2, P1, P2, Q of the rig file.
//
// Fusiello, Trucco and Verri, "A compact algorithm for rectification of stereo pairs" (Machine
// Vision and Applications 12, 2000; reference [12] of the seed stereo-color-face-localization):
// both cameras are rotated to one orientation whose x axis is the baseline,
//   e1 = (c2 - c1) / |c2 - c1|,  e2 = k x e1 / |k x e1|  (k: the old left optical axis),
//   e3 = e1 x e2,  R_rect = [e1^T; e2^T; e3^T],
// and share one intrinsic matrix A_n = (A1 + A2) / 2 (zero skew; we also make its pixels square,
// fx = fy = their mean, so that one focal length serves depth and Q), so that
//   P1 = A_n [I | 0],  P2 = A_n [I | -R_rect (c2 - c1)] = A_n [I | (-B, 0, 0)^T]
// in the left rectified frame (the seed's P_i). With c1 = 0 (the left camera frame) and
// c2 = -R^T T: R1 = R_rect, R2 = R_rect R^T. We then shift the shared principal point so that the
// mean of the two rectified image centres lands at the image centre (the shift Fusiello's own
// code applies), keeping cx equal in both images (zero disparity at infinity).
//
// Q maps [u, v, d, 1] to [X, Y, Z, W] in the left rectified frame:
//   Q = [1 0 0 -cx; 0 1 0 -cy; 0 0 0 f; 0 0 1/B 0].
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/stereo_calibration.h"
#include "headloc/core/rig.h"

namespace headloc {

enum class RectificationMethod {
  kFusiello,  // compact rectification, above (default; see docs/calibration.md)
  kOpenCV,    // cv::stereoRectify with CALIB_ZERO_DISPARITY, alpha as given
};

// "fusiello" | "opencv"; throws OptionError otherwise.
RectificationMethod parse_rectification_method(const std::string& text);
std::string to_string(RectificationMethod method);

struct Rectification {
  cv::Matx33d R1 = cv::Matx33d::eye(), R2 = cv::Matx33d::eye();
  cv::Matx34d P1, P2;
  cv::Matx44d Q;
};

// Fusiello-Trucco-Verri rectification for x_right = R x_left + T (T in metres).
Rectification rectify_fusiello(const cv::Matx33d& K1, const cv::Matx33d& K2, const cv::Matx33d& R,
                               const cv::Vec3d& T, cv::Size image_size);

// cv::stereoRectify (CALIB_ZERO_DISPARITY); alpha in [0, 1] or -1 (OpenCV's default scaling).
Rectification rectify_opencv(const cv::Matx33d& K1, const cv::Mat& D1, const cv::Matx33d& K2,
                             const cv::Mat& D2, const cv::Matx33d& R, const cv::Vec3d& T,
                             cv::Size image_size, double alpha = -1);

// The rig file's content from a calibration and a rectification.
Rig make_rig(const StereoCalibrationResult& calibration, const Rectification& rectification);
Rig make_rig(const StereoCalibrationResult& calibration, RectificationMethod method);

// Vertical misalignment of corresponding corners after undistortion and rectification with the
// rig (v_left - v_right per corner), pixels.
struct EpipolarError {
  double rms_px = 0;
  double max_px = 0;   // largest |v_left - v_right|
  double mean_px = 0;  // signed mean (a non-zero mean is a vertical offset)
  int points = 0;
};
EpipolarError epipolar_error(const Rig& rig, const std::vector<StereoView>& views);

// Fraction (0..1) of each rectified image's pixels whose source lies inside the raw image: how
// much of the rectified view shows the scene rather than black border.
struct RectifiedCoverage {
  double left = 0, right = 0;
};
RectifiedCoverage rectified_coverage(const Rig& rig);

}  // namespace headloc
