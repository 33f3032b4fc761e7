// The per-frame perception result the monitor consumes, and the interface of the pipeline that
// produces it (rectify, disparity, skin, heads: lib/stereo, lib/skin, lib/head).
//
// The monitor does not depend on how people are found: anything that turns a StereoFrame into
// heads with 3D positions in the left rectified frame (and, for presence without a face, a
// disparity map) can drive it. docs/monitor.md says which pipeline the program wires in.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/io/frame_source.h"
#include "headloc/track/kalman_tracker.h"
#include "headloc/track/roi.h"

namespace headloc {

struct HeadObservation {
  HeadObservation() = default;
  // (A constructor, not aggregate initialisation: the pose was added later, and {centre, box,
  // score} stays valid without a warning for the member it leaves out.)
  HeadObservation(const cv::Vec3d& center, const cv::Rect& head_box, double head_score,
                  std::optional<PoseMeasurement> head_pose = std::nullopt)
      : center_left(center), box(head_box), score(head_score), pose(std::move(head_pose)) {}
  cv::Vec3d center_left;  // head centre, metres, left rectified frame
  cv::Rect box;           // left rectified pixels (may be empty)
  double score = 0;       // detector score, higher is better
  // The head's pose (yaw, pitch, roll with a confidence per angle), when the pipeline estimates
  // one (attention on: PoseEstimator) and the head window had enough depth; nullopt otherwise.
  std::optional<PoseMeasurement> pose;
};

struct PerceptionResult {
  std::vector<HeadObservation> heads;
  // Left rectified disparity, CV_32F pixels, +inf invalid; empty if the pipeline makes none.
  // Used for the coverage fault and for presence without a face (the background).
  cv::Mat disparity;
  // Share of valid disparities in [0, 1]; nullopt if the pipeline makes no disparity.
  std::optional<double> disparity_coverage;
  // CV_8U, non-zero where a disparity was measured (before any hole filling); empty if the
  // pipeline has none (the coverage bands then use disparity). Interpolation fills a band without
  // any measurement from the rows above it, so the per-band coverage fault needs this mask.
  cv::Mat disparity_valid;
  // The left rectified image, if the pipeline makes one (for the live view). It may share the
  // pipeline's buffer: valid until the next process() call.
  cv::Mat left_rectified;
  // Pose estimation errors of this frame (one line per head whose estimator threw; that head's
  // pose is then unknown). Empty when every pose was estimated or none was asked for.
  std::vector<std::string> pose_errors;
  std::vector<std::pair<std::string, double>> stage_ms;  // per-stage latency
  double time_ms = 0;                                    // whole pipeline
};

class PerceptionPipeline {
 public:
  virtual ~PerceptionPipeline() = default;
  // Processes one pair; search is where to look for heads (the full frame or the tracks' ROIs).
  // May throw on a broken frame: the monitor turns that into a perception_error FAULT.
  virtual PerceptionResult process(const StereoFrame& frame, const SearchPlan& search) = 0;
  virtual std::string describe() const = 0;
};

}  // namespace headloc
