// Extra outputs of a calibration: ROS camera_info YAML and the rectified preview picture.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

enum class RigSide { kLeft, kRight };

// ROS sensor_msgs/CameraInfo YAML as camera_calibration_parsers reads it (image_width,
// image_height, camera_name, camera_matrix, distortion_model plumb_bob, distortion_coefficients,
// rectification_matrix, projection_matrix). The right camera's projection holds
// Tx = -fx * baseline, as ROS stereo expects.
std::string ros_camera_info_yaml(const Rig& rig, RigSide side, const std::string& camera_name);

// Writes DIR/left.yaml and DIR/right.yaml atomically. The folder must exist.
void write_ros_camera_info(const Rig& rig, const std::filesystem::path& dir);

// The rectified pair side by side (BGR), with horizontal lines every line_spacing_px rows so that
// a person sees at a glance whether features lie on the same line in both images. corners (raw
// left and right pixels, optional) are drawn after rectification.
cv::Mat make_rectified_preview(const Rig& rig, const cv::Mat& left, const cv::Mat& right,
                               const std::vector<cv::Point2f>& left_corners = {},
                               const std::vector<cv::Point2f>& right_corners = {},
                               int line_spacing_px = 24);

}  // namespace headloc
