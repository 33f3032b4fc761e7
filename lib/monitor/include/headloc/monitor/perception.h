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
#include "headloc/track/roi.h"

namespace headloc {

struct HeadObservation {
  cv::Vec3d center_left;  // head centre, metres, left rectified frame
  cv::Rect box;           // left rectified pixels (may be empty)
  double score = 0;       // detector score, higher is better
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
