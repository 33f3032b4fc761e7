// Fault detection on frames and on the pipeline: what makes the monitor go to FAULT.
//
// Image checks run on a sparse grid of pixels (every sample_stride-th pixel of every
// sample_stride-th row, grey), so they cost well under a millisecond at 640x480:
//  - black: mean grey below black_level (lens covered, lights off, camera dead);
//  - saturated: more than saturated_fraction of samples at or above saturated_level (blinded);
//  - frozen: mean absolute difference to the previous frame below frozen_diff for frozen_frames
//    frames in a row (a stuck driver repeating a buffer; real sensors always carry some noise);
//  - repeated rows: a run of rows at the bottom of the image, each exactly equal to the row above,
//    of at least repeated_rows_share of the height (frame_corrupt). It is the trace a truncated
//    JPEG leaves when a lenient decoder lets it through (OpenCV over libjpeg-turbo repeats the
//    last decoded row down to the bottom; a flat fill repeats too); a real sensor's noise makes
//    two whole rows equal essentially never. decode_image() refuses such frames at the source;
//    this is the second line;
// and timing checks: frame age past frame_deadline_ms (stale), |t_left - t_right| past max_skew_ms,
// processing past max_processing_ms (overrun), disparity coverage below min_disparity_coverage,
// and the coverage of each of coverage_bands horizontal bands below min_band_coverage
// (collapsed): a band of the image without disparity (the cut-off part of a damaged frame) is a
// fault even where the intact rest keeps the whole-frame share high.
// check_frame also runs the partly-covered-lens check (lens_check.h: each camera against the other,
// tile by tile) on every intact pair that is neither black, saturated nor corrupt.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/lens_check.h"
#include "headloc/monitor/rig_check.h"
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
  // Bottom rows each equal to the row above, as a share of the height, from which the frame is
  // corrupt; (0, 1], 0 disables. 0.05 = 24 rows at 480 (docs/monitor.md has the measurements).
  double repeated_rows_share = 0.05;
  double min_disparity_coverage = 0.02;  // share of valid disparities below this = collapsed, [0,1)
  int coverage_bands = 8;                // horizontal bands for the per-band coverage, [1, 64]
  double min_band_coverage = 0.005;      // share of valid disparities in any band below this =
                                         // collapsed, [0, 1); 0 disables
  double max_processing_ms = 100;        // processing time above this = overrun, ms, > 0
  double watchdog_ms = 500;     // pipeline silent this long = fault, ms, [frame_deadline_ms, 1e4]
  int sample_stride = 4;        // pixel step of the image checks, [1, 64]
  RigCheckOptions rig_check;    // the moved-camera check (rig_moved; rig_check.h)
  LensCheckOptions lens_check;  // the partly-covered-lens check (lens_obstructed; lens_check.h)
  void validate() const;
};

// Share of valid disparities in each of `bands` horizontal bands (band i covers rows
// [rows * i / bands, rows * (i + 1) / bands)), top first. measured is either a CV_8U mask
// (non-zero = measured, the disparity engine's pre-interpolation `valid`) or a CV_32F disparity
// (finite and > 0 = valid, every stride-th pixel of every stride-th row). Empty input: no bands.
std::vector<double> disparity_band_coverage(const cv::Mat& measured, int bands, int stride = 1);

// Rows at the bottom of image each byte-for-byte equal to the row above (0 for a normal frame).
int repeated_bottom_rows(const cv::Mat& image);

// Per-frame image statistics used by the checks (exposed for logs and tests).
struct ImageStats {
  double mean = 0;                         // mean grey of the samples
  double saturated_share = 0;              // share of samples >= saturated_level
  std::optional<double> diff_to_previous;  // mean |grey - previous grey|, if a previous exists
  int repeated_bottom_rows = 0;            // repeated_bottom_rows() of the image
};

// Stateful (it remembers the previous frame of each camera for the frozen check).
class FrameFaultDetector {
 public:
  // rig: the lens check compares the cameras on its rectified grid (LensCheck); nullptr: on
  // the raw images' grid.
  explicit FrameFaultDetector(FaultOptions options = {}, const Rig* rig = nullptr);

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
  // A disparity_collapsed fault if any band's coverage (disparity_band_coverage, options().
  // coverage_bands bands) is below min_band_coverage; image_rows names the bands' rows.
  std::vector<Fault> check_bands(const std::vector<double>& band_coverage, int image_rows) const;

  const ImageStats& left_stats() const { return stats_[0]; }
  // The lens check's evidence on the latest pair it judged.
  const LensObstruction& lens() const { return lens_.last(); }
  const ImageStats& right_stats() const { return stats_[1]; }
  const FaultOptions& options() const { return options_; }

 private:
  void check_image(int side, const cv::Mat& image, std::vector<Fault>& faults);

  FaultOptions options_;
  cv::Mat previous_[2];  // sampled grey of the previous frame
  int unchanged_[2] = {0, 0};
  ImageStats stats_[2];
  LensCheck lens_;
};

}  // namespace headloc
