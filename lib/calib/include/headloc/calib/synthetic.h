// Synthetic stereo calibration views: a known board seen by a known rig from random poses, with
// Gaussian corner noise. For tests and benchmarks (the ground truth is known exactly).
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"
#include "headloc/calib/stereo_calibration.h"

namespace headloc {

struct SyntheticRig {
  cv::Size image_size{640, 480};
  cv::Matx33d K1{520, 0, 322, 0, 518, 238, 0, 0, 1};
  cv::Matx33d K2{530, 0, 316, 0, 529, 244, 0, 0, 1};
  cv::Vec<double, 5> D1{-0.25, 0.08, 0.001, -0.0005, -0.01};  // k1 k2 p1 p2 k3
  cv::Vec<double, 5> D2{-0.22, 0.05, -0.0008, 0.0012, 0.0};
  cv::Matx33d R = cv::Matx33d::eye();  // right_from_left
  cv::Vec3d T{-0.12, 0.002, 0.001};    // right_from_left, metres
};

struct SyntheticViewOptions {
  int views = 15;               // number of board poses, >= 1
  double noise_px = 0.1;        // corner noise standard deviation, pixels, >= 0
  double min_distance_m = 0.5;  // board centre distance range from the left camera, metres
  double max_distance_m = 0.9;
  double max_tilt_rad = 0.6;  // board tilt about its x and y axes, radians
  std::uint64_t seed = 1;     // random generator seed
};

// Views whose whole board lies inside both images (poses are drawn until they do).
std::vector<StereoView> make_synthetic_views(const SyntheticRig& rig, const BoardSpec& board,
                                             const SyntheticViewOptions& options);

}  // namespace headloc
