// Geometry of commissioning a cell (docs/commissioning.md): points triangulated from a rectified
// pair, a plane fitted through them, the floor written into the rig file, and a grid drawn on
// the floor of the left rectified image to show the user what was measured.
//
// Planes are n.x + d = 0 in the left rectified frame with unit n pointing up: towards the camera
// for a camera above the floor, so that d > 0 is the camera's height above the plane (Rig).
#pragma once

#include <filesystem>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

// The point seen at left rectified pixel `left` and right rectified pixel `right` (same row up
// to noise): disparity d = u_left - u_right, Z = f B / d, X = (u_left - cx) Z / f,
// Y = ((v_left + v_right) / 2 - cy) Z / f. Metres, left rectified frame. d <= 0 is a point at
// or beyond infinity: returns NaNs (the caller refuses it).
cv::Vec3d triangulate_rectified(const Rig& rig, cv::Point2d left, cv::Point2d right);

struct PlaneFit {
  cv::Vec4d plane;   // n.x + d = 0, unit n, oriented so that d >= 0 (n towards the origin)
  double rms_m = 0;  // RMS distance of the points from it, metres
  double max_m = 0;  // largest distance, metres
  int points = 0;
};

// Least-squares plane (the smallest eigenvector of the points' scatter). Throws Error with fewer
// than 3 points or points on a line (no plane).
PlaneFit fit_plane(const std::vector<cv::Vec3d>& points);

// Angle between two planes' normals, degrees (0..180).
double plane_angle_deg(const cv::Vec4d& a, const cv::Vec4d& b);

// The plane's tilt: the angle between its normal and the camera's -y axis, degrees (the camera's
// pitch below the horizontal, for a camera without roll).
double plane_tilt_deg(const cv::Vec4d& plane);

// The plane moved by offset_m along its normal (towards the camera for offset_m > 0): the floor
// under a board of thickness t lying on it is the board's plane moved by -t.
cv::Vec4d offset_plane(const cv::Vec4d& plane, double offset_m);

// Reads the rig file, sets floor_plane and camera_height (= d), keeps the previous file as
// PATH.bak (when backup is set and the file exists) and writes the rig atomically. Throws
// FileError / Error on an unreadable rig or a plane that does not face the camera (d <= 0).
void write_rig_floor(const std::filesystem::path& rig_file, const cv::Vec4d& plane,
                     bool backup = true);

// Draws a grid of cell_m squares on the plane, up to extent_m from the point under the camera,
// onto the left rectified image (8-bit BGR, the rig's size), projected with P1; the lines behind
// the camera or outside the image are clipped. The origin (the camera's foot) is marked.
void draw_floor_grid(cv::Mat& image_bgr, const Rig& rig, const cv::Vec4d& plane,
                     double cell_m = 0.5, double extent_m = 8.0,
                     const cv::Scalar& colour = cv::Scalar(0, 255, 255));

}  // namespace headloc
