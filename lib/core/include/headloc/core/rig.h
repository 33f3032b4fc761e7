// The calibrated stereo rig and its file (OpenCV FileStorage YAML, as cv::stereoCalibrate and
// cv::stereoRectify produce it).
//
// Conventions: x_right = R x_left + T (metres); R1, R2 rotate each raw camera frame into its
// rectified frame; P1, P2 (3x4) project points of the left rectified frame into each rectified
// image; Q (4x4) maps [u, v, d, 1] to homogeneous points in the left rectified frame. The left
// rectified camera is the reference frame of every 3D output.
#pragma once

#include <filesystem>
#include <iosfwd>
#include <optional>

#include <opencv2/core.hpp>

namespace headloc {

struct Rig {
  cv::Size image_size;                        // pixels; both cameras share it
  cv::Matx33d K1 = cv::Matx33d::eye();        // left intrinsics (fx 0 cx; 0 fy cy; 0 0 1), pixels
  cv::Mat D1 = cv::Mat::zeros(1, 5, CV_64F);  // left distortion (k1 k2 p1 p2 [k3 [k4 k5 k6]]), 1xN
  cv::Matx33d K2 = cv::Matx33d::eye();
  cv::Mat D2 = cv::Mat::zeros(1, 5, CV_64F);
  cv::Matx33d R = cv::Matx33d::eye();  // right_from_left rotation
  cv::Vec3d T{0, 0, 0};                // right_from_left translation, metres
  cv::Matx33d R1 = cv::Matx33d::eye(), R2 = cv::Matx33d::eye();  // rectifying rotations
  cv::Matx34d P1, P2;  // rectified projections, pixels; P2(0,3) = -f * baseline
  cv::Matx44d Q;       // disparity-to-depth
  double rms = 0.0;    // stereo reprojection RMS of the calibration, pixels

  // Optional scene geometry: floor plane n.x + d = 0 in the left rectified frame, n (unit) pointing
  // up (towards the camera for a camera above the floor), and the camera's height above it, metres.
  std::optional<cv::Vec4d> floor_plane;
  std::optional<double> camera_height;

  // Rectified focal length (pixels) and baseline (metres, positive) from P1, P2.
  double focal_px() const { return P1(0, 0); }
  double baseline_m() const { return P2(0, 0) != 0.0 ? -P2(0, 3) / P2(0, 0) : 0.0; }
  // Principal point of the rectified left image (pixels).
  cv::Point2d principal_point() const { return {P1(0, 2), P1(1, 2)}; }

  // Throws Error naming the field and the value: positive image size, finite values everywhere,
  // K upper-triangular with positive focal lengths, R, R1, R2 orthonormal with det +1, non-zero
  // baseline, distortion of 4, 5, 8, 12 or 14 terms, unit floor-plane normal.
  void validate() const;
};

// A rig for rectified input (no distortion, identity rotations): focal f, principal point (cx, cy),
// baseline in metres. Used for pairs that are already rectified, and by tests.
Rig make_rectified_rig(cv::Size image_size, double focal_px, cv::Point2d principal_point,
                       double baseline_m);

// Reads and validates a rig file. Throws FileError naming the file and the key.
Rig read_rig(const std::filesystem::path& path);

// Validates and writes the rig atomically (nothing half-written on failure).
void write_rig(const Rig& rig, const std::filesystem::path& path);

// Throws Error unless the rig was calibrated for images of this size ("rig.yml is for 640x480,
// the image is 320x240").
void require_image_size(const Rig& rig, cv::Size image_size, const std::string& what);

std::ostream& operator<<(std::ostream& os, const Rig& rig);

}  // namespace headloc
