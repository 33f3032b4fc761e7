// Region of interest for the next frame (depth-verified-tracking-head-pose.txt, III.C, Algorithm
// 1).
//
// The predicted head centre p' (left rectified frame) projects to (u, v) = P1 p'. The head's size
// in pixels is h = f * head_size_m / z' (pinhole; the seed's eq. 3 fits the same relation for its
// Kinect, and our rig gives it exactly). The ROI is centred on (u, v), of side h * factor * margin
// with the seed's size factor (eq. 5) factor = 0.00053 * depth_mm + 0.8667, depth in millimetres
// (1.40 at 1 m, 2.99 at 4 m: the farther, the less precise the prediction in pixels relative to
// the head). margin (default 1) widens it further for fast motion.
//
// The search plan: the full frame when there is no track, a track was lost, or every
// full_search_every frames (to find newcomers); otherwise the union of the tracks' ROIs.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/track/kalman_tracker.h"

namespace headloc {

// Eq. 5: the ROI size factor at depth_m (metres; the seed's fit is in millimetres).
constexpr double roi_size_factor(double depth_m) { return 0.00053 * depth_m * 1000.0 + 0.8667; }

struct RoiOptions {
  double head_size_m = 0.25;   // head height used for the ROI size, metres, (0, 1]
  double margin = 1.0;         // extra scale on the eq. 5 size, [1, 10]
  int full_search_every = 10;  // full-frame search period, frames, >= 1
  void validate() const;
};

// The ROI around a predicted head centre, clipped to the image; empty if it projects outside or
// lies behind the camera. P1 is the rectified left projection (3x4).
cv::Rect predict_roi(const cv::Vec3d& p_left, const cv::Matx34d& P1, cv::Size image_size,
                     const RoiOptions& options);

struct SearchPlan {
  bool full_frame = true;
  std::vector<cv::Rect> rois;  // when !full_frame: the areas to search (may overlap)
  // Share of the image the plan searches (1 for full frame), for metrics.
  double area_share = 1.0;
};

// Plan for the frame at frame_index, dt_s after the tracker's last update.
SearchPlan plan_search(const KalmanTracker& tracker, double dt_s, std::uint64_t frame_index,
                       const cv::Matx34d& P1, cv::Size image_size, const RoiOptions& options);

}  // namespace headloc
