// Live capture logic, free of cameras so that tests can drive it: decide when a detected board is
// held still and new enough to keep, and track which parts of the images the kept views cover.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/stereo_calibration.h"

namespace headloc {

struct CaptureOptions {
  double still_px = 1.5;       // max mean corner motion between consecutive frames, pixels, > 0
  int still_frames = 5;        // consecutive still frames before a capture, >= 1
  double min_novelty_px = 25;  // min mean corner distance to every kept view, pixels, >= 0
  int target_views = 20;       // views after which calibration may start, >= 3
  int coverage_cols = 8;       // coverage grid over each image, cells, >= 1
  int coverage_rows = 6;
  void validate() const;
};

// Cells of a grid over the image that some kept board corner fell in.
class CoverageGrid {
 public:
  CoverageGrid(cv::Size image_size, int cols, int rows);
  void add(const std::vector<cv::Point2f>& corners);
  double covered_fraction() const;  // 0..1
  bool covered(int col, int row) const;
  int cols() const { return cols_; }
  int rows() const { return rows_; }
  cv::Rect cell_rect(int col, int row) const;  // pixels

 private:
  cv::Size image_size_;
  int cols_, rows_;
  std::vector<unsigned char> cells_;
};

enum class CaptureEvent {
  kNoBoard,     // the board is not in both views
  kMoving,      // the board moves
  kSettling,    // still, counting frames
  kTooSimilar,  // still, but too close to a kept view
  kCaptured,    // kept
};
std::string to_string(CaptureEvent event);

class CaptureSession {
 public:
  CaptureSession(cv::Size image_size, const CaptureOptions& options);
  // One frame's detections (std::nullopt: not found). force: capture now if the board is in
  // both views (a key press), regardless of stillness and novelty.
  CaptureEvent update(const std::optional<std::vector<cv::Point2f>>& left,
                      const std::optional<std::vector<cv::Point2f>>& right, bool force = false);
  const std::vector<StereoView>& views() const { return views_; }
  const CoverageGrid& left_coverage() const { return left_coverage_; }
  const CoverageGrid& right_coverage() const { return right_coverage_; }
  bool enough_views() const { return static_cast<int>(views_.size()) >= options_.target_views; }
  int still_count() const { return still_count_; }

 private:
  CaptureOptions options_;
  std::vector<StereoView> views_;
  CoverageGrid left_coverage_, right_coverage_;
  std::vector<cv::Point2f> previous_left_, previous_right_;
  int still_count_ = 0;
};

// Mean distance between corresponding corners (same size), pixels.
double mean_corner_distance(const std::vector<cv::Point2f>& a, const std::vector<cv::Point2f>& b);

}  // namespace headloc
