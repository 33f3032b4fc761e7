#include "headloc/monitor/faults.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"

namespace headloc {

namespace {

std::string num(double v) { return significant(v, 4); }

// Every stride-th pixel of every stride-th row, grey.
cv::Mat sample_gray(const cv::Mat& image, int stride) {
  const int rows = (image.rows + stride - 1) / stride;
  const int cols = (image.cols + stride - 1) / stride;
  cv::Mat out(rows, cols, CV_8U);
  const int channels = image.channels();
  for (int r = 0; r < rows; ++r) {
    const std::uint8_t* src = image.ptr<std::uint8_t>(r * stride);
    std::uint8_t* dst = out.ptr<std::uint8_t>(r);
    for (int c = 0; c < cols; ++c) {
      const std::uint8_t* p = src + static_cast<std::ptrdiff_t>(c) * stride * channels;
      if (channels >= 3) {
        // ITU-R BT.601 luma in integer arithmetic (B, G, R order).
        dst[c] = static_cast<std::uint8_t>((29 * p[0] + 150 * p[1] + 77 * p[2] + 128) >> 8);
      } else {
        dst[c] = p[0];
      }
    }
  }
  return out;
}

}  // namespace

std::vector<double> disparity_band_coverage(const cv::Mat& measured, int bands, int stride) {
  std::vector<double> out;
  if (measured.empty() || bands < 1) return out;
  stride = std::max(1, stride);
  const bool mask = measured.type() == CV_8UC1;
  for (int b = 0; b < bands; ++b) {
    const int r0 = measured.rows * b / bands, r1 = measured.rows * (b + 1) / bands;
    std::size_t valid = 0, total = 0;
    if (mask) {
      if (r1 > r0) valid = static_cast<std::size_t>(cv::countNonZero(measured.rowRange(r0, r1)));
      total = static_cast<std::size_t>(r1 - r0) * static_cast<std::size_t>(measured.cols);
    } else {
      // Rows on the global stride grid, so that the bands together sample what
      // disparity_coverage() samples.
      for (int r = (r0 + stride - 1) / stride * stride; r < r1; r += stride) {
        const float* p = measured.ptr<float>(r);
        for (int c = 0; c < measured.cols; c += stride, ++total)
          if (std::isfinite(p[c]) && p[c] > 0) ++valid;
      }
    }
    out.push_back(total ? static_cast<double>(valid) / static_cast<double>(total) : 0.0);
  }
  return out;
}

int repeated_bottom_rows(const cv::Mat& image) {
  if (image.rows < 2) return 0;
  const std::size_t bytes = static_cast<std::size_t>(image.cols) * image.elemSize();
  int n = 0;
  for (int r = image.rows - 1; r >= 1; --r, ++n)
    if (std::memcmp(image.ptr(r), image.ptr(r - 1), bytes) != 0) break;
  return n;
}

void FaultOptions::validate() const {
  constexpr double kMaxFrameDeadlineMs = 5000, kMaxWatchdogMs = 10000;  // in the messages too
  // Upper bounds: a frame up to frame_deadline_ms old is acted on, so the deadline adds to the
  // response time T of ISO 13855 (1.6 mm per ms at walking speed); beyond 5 s (8 m walked) the
  // check is off in all but name. The watchdog may wait for one frame deadline (the pipeline is
  // legitimately silent while it waits for a late frame, then reports the timeout itself) and at
  // most 10 s, so a hung pipeline is reported within seconds.
  require_option(frame_deadline_ms > 0 && frame_deadline_ms <= kMaxFrameDeadlineMs,
                 "faults.frame_deadline_ms", num(frame_deadline_ms),
                 "a positive number of ms, at most 5000");
  require_option(max_skew_ms >= 0 && std::isfinite(max_skew_ms), "faults.max_skew_ms",
                 num(max_skew_ms), "a non-negative number of ms");
  require_option(black_level >= 0 && black_level <= 255, "faults.black_level", num(black_level),
                 "0 to 255");
  require_option(saturated_level >= 0 && saturated_level <= 255, "faults.saturated_level",
                 num(saturated_level), "0 to 255");
  require_option(saturated_fraction > 0 && saturated_fraction <= 1, "faults.saturated_fraction",
                 num(saturated_fraction), "a share in (0, 1]");
  require_option(frozen_diff >= 0 && std::isfinite(frozen_diff), "faults.frozen_diff",
                 num(frozen_diff), "a non-negative grey difference");
  require_option(frozen_frames >= 0, "faults.frozen_frames", std::to_string(frozen_frames),
                 "0 (off) or more frames");
  require_option(repeated_rows_share >= 0 && repeated_rows_share <= 1, "faults.repeated_rows_share",
                 num(repeated_rows_share), "a share in [0, 1] (0 = off)");
  require_option(coverage_bands >= 1 && coverage_bands <= 64, "faults.coverage_bands",
                 std::to_string(coverage_bands), "1 to 64 bands");
  require_option(min_band_coverage >= 0 && min_band_coverage < 1, "faults.min_band_coverage",
                 num(min_band_coverage), "a share in [0, 1) (0 = off)");
  require_option(min_disparity_coverage >= 0 && min_disparity_coverage < 1,
                 "faults.min_disparity_coverage", num(min_disparity_coverage), "a share in [0, 1)");
  require_option(max_processing_ms > 0 && std::isfinite(max_processing_ms),
                 "faults.max_processing_ms", num(max_processing_ms), "a positive number of ms");
  require_option(watchdog_ms > 0 && watchdog_ms <= kMaxWatchdogMs, "faults.watchdog_ms",
                 num(watchdog_ms), "a positive number of ms, at most 10000");
  require_option(watchdog_ms >= frame_deadline_ms, "faults.watchdog_ms", num(watchdog_ms),
                 "at least faults.frame_deadline_ms (" + num(frame_deadline_ms) +
                     "): a watchdog shorter than the frame deadline trips on every late frame "
                     "instead of the frame deadline naming the cause");
  require_option(sample_stride >= 1 && sample_stride <= 64, "faults.sample_stride",
                 std::to_string(sample_stride), "1 to 64 pixels");
  rig_check.validate();
  lens_check.validate();
}

FrameFaultDetector::FrameFaultDetector(FaultOptions options, const Rig* rig)
    : options_(options), lens_(options.lens_check, rig) {
  options_.validate();
}

void FrameFaultDetector::check_image(int side, const cv::Mat& image, std::vector<Fault>& faults) {
  const char* name = side == 0 ? "left" : "right";
  ImageStats& stats = stats_[side];
  stats = {};
  if (image.empty() || image.depth() != CV_8U) {
    faults.push_back({FaultCode::kBadFrame, std::string(name) + " image is empty or not 8-bit"});
    previous_[side].release();
    return;
  }
  const cv::Mat grey = sample_gray(image, options_.sample_stride);
  stats.mean = cv::mean(grey)[0];
  const int saturated = cv::countNonZero(grey >= options_.saturated_level);
  stats.saturated_share = static_cast<double>(saturated) / static_cast<double>(grey.total());
  if (stats.mean < options_.black_level)
    faults.push_back({side == 0 ? FaultCode::kLeftBlack : FaultCode::kRightBlack,
                      std::string(name) + " image black: mean grey " + num(stats.mean) + " < " +
                          num(options_.black_level)});
  if (stats.saturated_share >= options_.saturated_fraction)
    faults.push_back({side == 0 ? FaultCode::kLeftSaturated : FaultCode::kRightSaturated,
                      std::string(name) + " image saturated: " + num(100 * stats.saturated_share) +
                          "% of pixels >= " + num(options_.saturated_level)});
  // Checked on every pixel, not the sparse grid: a whole row equal to its neighbour is the trace.
  // The scan stops at the first row that differs (the bottom row of a normal frame).
  stats.repeated_bottom_rows = repeated_bottom_rows(image);
  if (options_.repeated_rows_share > 0 &&
      stats.repeated_bottom_rows >= options_.repeated_rows_share * image.rows)
    faults.push_back({FaultCode::kFrameCorrupt,
                      std::string(name) + " image: the bottom " +
                          std::to_string(stats.repeated_bottom_rows) + " of " +
                          std::to_string(image.rows) +
                          " rows repeat the row above exactly (a truncated or damaged frame; "
                          "limit " +
                          num(100 * options_.repeated_rows_share) + "% of the height)"});
  if (previous_[side].size() == grey.size()) {
    cv::Mat diff;
    cv::absdiff(grey, previous_[side], diff);
    stats.diff_to_previous = cv::mean(diff)[0];
    unchanged_[side] = *stats.diff_to_previous < options_.frozen_diff ? unchanged_[side] + 1 : 0;
  } else {
    unchanged_[side] = 0;
  }
  previous_[side] = grey;
  if (options_.frozen_frames > 0 && unchanged_[side] >= options_.frozen_frames)
    faults.push_back({side == 0 ? FaultCode::kLeftFrozen : FaultCode::kRightFrozen,
                      std::string(name) + " image frozen: " + std::to_string(unchanged_[side]) +
                          " frames in a row differ by < " + num(options_.frozen_diff) +
                          " grey levels"});
}

std::vector<Fault> FrameFaultDetector::check_frame(const Input& input) {
  std::vector<Fault> faults;
  if (!input.left || !input.right) {
    faults.push_back(
        {FaultCode::kCameraLost, std::string(!input.left ? "left" : "right") + " image missing"});
    return faults;
  }
  check_image(0, *input.left, faults);
  check_image(1, *input.right, faults);
  if (input.left->size() != input.right->size())
    faults.push_back({FaultCode::kBadFrame, "left and right images differ in size"});
  // A pair already faulted as bad, corrupt, black or saturated is not compared (that fault names
  // it: the repeated rows of a cut frame are flat too).
  const bool judged = std::none_of(faults.begin(), faults.end(), [](const Fault& f) {
    return f.code == FaultCode::kBadFrame || f.code == FaultCode::kFrameCorrupt ||
           f.code == FaultCode::kLeftBlack || f.code == FaultCode::kRightBlack ||
           f.code == FaultCode::kLeftSaturated || f.code == FaultCode::kRightSaturated;
  });
  if (judged)
    if (std::optional<Fault> f = lens_.update(*input.left, *input.right))
      faults.push_back(std::move(*f));
  const double skew_ms = std::abs(static_cast<double>(input.t_left_ns - input.t_right_ns)) * 1e-6;
  if (skew_ms > options_.max_skew_ms)
    faults.push_back({FaultCode::kSkew, "left/right skew " + num(skew_ms) + " ms > " +
                                            num(options_.max_skew_ms) + " ms"});
  const double age_ms =
      static_cast<double>(input.now_ns - std::min(input.t_left_ns, input.t_right_ns)) * 1e-6;
  if (age_ms > options_.frame_deadline_ms)
    faults.push_back({FaultCode::kFrameStale, "frame " + num(age_ms) + " ms old > " +
                                                  num(options_.frame_deadline_ms) + " ms"});
  return faults;
}

std::vector<Fault> FrameFaultDetector::check_result(std::optional<double> disparity_coverage,
                                                    double processing_ms) const {
  std::vector<Fault> faults;
  if (disparity_coverage && *disparity_coverage < options_.min_disparity_coverage)
    faults.push_back({FaultCode::kDisparityCollapsed,
                      "disparity coverage " + num(100 * *disparity_coverage) + "% < " +
                          num(100 * options_.min_disparity_coverage) + "%"});
  if (processing_ms > options_.max_processing_ms)
    faults.push_back({FaultCode::kProcessingOverrun, "processing " + num(processing_ms) + " ms > " +
                                                         num(options_.max_processing_ms) + " ms"});
  return faults;
}

std::vector<Fault> FrameFaultDetector::check_bands(const std::vector<double>& band_coverage,
                                                   int image_rows) const {
  std::vector<Fault> faults;
  if (options_.min_band_coverage <= 0 || band_coverage.empty()) return faults;
  const int bands = static_cast<int>(band_coverage.size());
  int below = 0, worst = 0;
  for (int b = 0; b < bands; ++b) {
    if (band_coverage[b] < options_.min_band_coverage) ++below;
    if (band_coverage[b] < band_coverage[worst]) worst = b;
  }
  if (below == 0) return faults;
  faults.push_back({FaultCode::kDisparityCollapsed,
                    "disparity coverage below " + num(100 * options_.min_band_coverage) + "% in " +
                        std::to_string(below) + " of " + std::to_string(bands) +
                        " image bands (worst: rows " + std::to_string(image_rows * worst / bands) +
                        "-" + std::to_string(image_rows * (worst + 1) / bands - 1) + ", " +
                        num(100 * band_coverage[worst]) + "%)"});
  return faults;
}

}  // namespace headloc
