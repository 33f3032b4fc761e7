// An ArUco marker located in 3D by the stereo rig (docs/commissioning.md): the hazard point of a
// cell found from a marker placed at the robot's base instead of typed coordinates.
//
// OpenCV's aruco module (Debian's libopencv-contrib-dev) finds the marker's four corners in each
// rectified view (sub-pixel refined; the corners come in the marker's own order, top-left
// clockwise, in both views). The centre is the intersection of the diagonals in each view (the
// projection of the marker's centre under perspective), triangulated with the rig
// (floor_geometry.h); so are the four corners, whose mean side checks the scale.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

// "4x4_50", "4x4_100", "4x4_250", "4x4_1000", "5x5_..", "6x6_..", "7x7_..", "original" (the
// predefined ArUco dictionaries). Throws OptionError naming the value otherwise.
int aruco_dictionary_id(const std::string& name);

// The marker as a printable picture: 8-bit BGR, side_px of marker inside a white margin of
// margin_px. Throws OptionError on an id outside the dictionary or side_px too small.
cv::Mat draw_marker_picture(const std::string& dictionary, int id, int side_px, int margin_px = 0);

struct MarkerOptions {
  std::string dictionary = "4x4_50";
  double side_m = 0;              // the printed marker's side, metres; 0: not checked
  double max_side_error = 0.1;    // |measured side / side_m - 1| at most; (0, 1)
  double max_row_error_px = 1.5;  // RMS |v_left - v_right| of the corners, pixels; > 0
  // Throws OptionError naming the field and the value.
  void validate() const;
};

struct MarkerLocation {
  bool ok = false;
  std::string refused;  // why not ("" when ok)
  bool found_left = false, found_right = false;
  std::vector<int> ids_left, ids_right;  // every marker seen (for the message)
  std::array<cv::Point2f, 4> corners_left{}, corners_right{};  // rectified pixels
  std::array<cv::Vec3d, 4> corners_3d{};                       // left rectified frame, metres
  cv::Vec3d center_left{0, 0, 0};                              // the marker's centre, metres
  double side_m = 0;                                           // mean triangulated side
  double row_error_rms_px = 0;
};

// Finds marker `id` in both rectified views (8-bit BGR or grey, the rig's size) and locates it.
// Not found, or a check failed: ok false and refused says why.
MarkerLocation locate_marker(const Rig& rig, const cv::Mat& left_rect, const cv::Mat& right_rect,
                             int id, const MarkerOptions& options = {});

}  // namespace headloc
