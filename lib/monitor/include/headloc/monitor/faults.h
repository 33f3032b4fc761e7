// Fault detection on frames and on the pipeline: what makes the monitor go to FAULT.
//
// Image checks run on a sparse grid of pixels (every sample_stride-th pixel of every
// sample_stride-th row, grey), so they cost well under a millisecond at 640x480:
//  - black: mean grey below black_level (lens covered, lights off, camera dead);
//  - saturated: more than saturated_fraction of samples at or above saturated_level (blinded);
//  - frozen: mean absolute difference to the previous frame below frozen_diff for frozen_frames
//    frames in a row (a stuck driver repeating a buffer; real sensors always carry some noise);
// and timing checks: frame age past frame_deadline_ms (stale), |t_left - t_right| past max_skew_ms,
// processing past max_processing_ms (overrun), disparity coverage below min_disparity_coverage.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/safety_state.h"

namespace headloc {

struct FaultOptions {
  double frame_deadline_ms = 250;    // oldest acceptable frame age / frame gap, ms, (0, 5000]
  double max_skew_ms = 15;           // largest |t_left - t_right|, ms, >= 0
  double black_level = 12;           // mean grey below this = black, [0, 255]
  double saturated_level = 250;      // grey at or above this counts as saturated, [0, 255]
  double saturated_fraction = 0.85;  // share of saturated samples that means blinded, (0, 1]
  double frozen_diff = 0.2;          // mean |frame - previous| below this = unchanged, grey levels
  int frozen_frames = 15;            // unchanged frames in a row that mean frozen; 0 disables
  double min_disparity_coverage = 0.02;  // share of valid disparities below this = collapsed, [0,1)
  double max_processing_ms = 100;        // processing time above this = overrun, ms, > 0
  double watchdog_ms = 500;  // pipeline silent this long = fault, ms, [frame_deadline_ms, 1e4]
  int sample_stride = 4;     // pixel step of the image checks, [1, 64]
  void validate() const;
};

// Per-frame image statistics used by the checks (exposed for logs and tests).
struct ImageStats {
  double mean = 0;                         // mean grey of the samples
  double saturated_share = 0;              // share of samples >= saturated_level
  std::optional<double> diff_to_previous;  // mean |grey - previous grey|, if a previous exists
};

// Stateful (it remembers the previous frame of each camera for the frozen check).
class FrameFaultDetector {
 public:
  explicit FrameFaultDetector(FaultOptions options = {});

  struct Input {
    const cv::Mat* left = nullptr;  // BGR or grey; nullptr = missing
    const cv::Mat* right = nullptr;
    std::int64_t t_left_ns = 0;  // capture times, same clock as now_ns
    std::int64_t t_right_ns = 0;
    std::int64_t now_ns = 0;  // when the frame is judged
  };
  // Faults of the images and timestamps of one frame.
  std::vector<Fault> check_frame(const Input& input);
  // Faults of the pipeline's result for that frame.
  std::vector<Fault> check_result(std::optional<double> disparity_coverage,
                                  double processing_ms) const;

  const ImageStats& left_stats() const { return stats_[0]; }
  const ImageStats& right_stats() const { return stats_[1]; }
  const FaultOptions& options() const { return options_; }

 private:
  void check_image(int side, const cv::Mat& image, std::vector<Fault>& faults);

  FaultOptions options_;
  cv::Mat previous_[2];  // sampled grey of the previous frame
  int unchanged_[2] = {0, 0};
  ImageStats stats_[2];
};

}  // namespace headloc
