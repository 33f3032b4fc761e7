// The floor plane fitted to a disparity map (head_locator.h, step 8), for rigs without a surveyed
// floor.
//
// RANSAC over 3D points sampled every 8 pixels: the plane with the most inliers (within
// tolerance_m) among those whose normal points up within the expected tilt range, then a
// least-squares refinement on its inliers (the smallest eigenvector of their scatter, Eigen).
//
// The fit refuses a plane it cannot see rather than inventing one (issue 11: a person 0.4 m in
// front of a wall, no floor in view, got a "floor" through the wall and his body, and the height
// gate then rejected his head). A plane is refused when
//  - too few points support it (min_inliers, min_inlier_share of the sampled points),
//  - its inliers cover too small an area on the plane (min_area_m2: a box top, a table, a patch
//    of wall seen through a gap is not a floor),
//  - it is not below the camera by a plausible mounting height (min/max_camera_height_m; with
//    the rig's camera_height known, within camera_height_tolerance_m of it),
//  - it is not the lowest surface: more than max_below_share of the sampled points lie more than
//    below_margin_m under it (nothing is seen through a floor; a plane through a wall, a machine
//    and a person, which RANSAC finds where no floor is in view, has points on both sides),
//  - its tilt (the angle between its normal and the camera's -y axis: the camera's pitch for a
//    camera without roll) is outside [min_tilt_rad, max_tilt_rad].
// A refused fit returns no plane and says why; the locator then runs without the height gate.
#pragma once

#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

struct FloorFitOptions {
  double tolerance_m = 0.04;         // inlier distance from the plane, metres; > 0
  int iterations = 300;              // RANSAC samples; 1..100000
  int min_inliers = 50;              // at least this many inliers; >= 3
  double min_inlier_share = 0.10;    // and at least this share of the sampled points; 0..1
  double min_area_m2 = 1.0;          // area of the inliers' convex hull on the plane; >= 0
  double min_tilt_rad = 0.0;         // normal from the camera's -y axis (the pitch), radians
  double max_tilt_rad = 1.2;         // min_tilt_rad..pi/2
  double min_camera_height_m = 0.8;  // the camera above the plane at least this (a table or a
                                     // machine top under a camera is not the floor); > 0
  double max_camera_height_m = 8.0;  // > min_camera_height_m
  double max_below_share = 0.05;     // of the sampled points under the plane; 0..1
  double below_margin_m = 0.15;      // "under": farther than this below it, metres; > tolerance_m
  double camera_height_tolerance_m = 0.3;  // with Rig::camera_height: |d - height| at most this
  double max_depth_m = 30.0;               // points farther are not sampled; > 0
  unsigned seed = 1;

  // Throws OptionError naming the field and the value.
  void validate() const;
};

struct FloorFit {
  std::optional<cv::Vec4d> plane;  // n.x + d = 0, unit n pointing up; none when refused
  int points = 0;                  // sampled 3D points
  int inliers = 0;                 // of the best plane
  double area_m2 = 0;              // its inliers' convex hull on the plane
  double below_share = 0;          // share of the sampled points under it
  double tilt_rad = 0;             // its normal from the camera's -y axis
  double camera_height_m = 0;      // d
  std::string refused;             // why there is no plane ("" when there is one)
};

// valid (optional, CV_8UC1): only pixels non-zero there are sampled (the engine's measured
// pixels: interpolated disparities would invent surface where there is none).
FloorFit fit_floor(const Rig& rig, const cv::Mat& disparity, const FloorFitOptions& options = {},
                   const cv::Mat& valid = cv::Mat());

// fit_floor(...).plane with the default refusal rules and the given tolerance, tilt and seed.
std::optional<cv::Vec4d> fit_floor_plane(const Rig& rig, const cv::Mat& disparity,
                                         double tolerance_m = 0.04, double max_tilt_rad = 1.2,
                                         unsigned seed = 1);

}  // namespace headloc
