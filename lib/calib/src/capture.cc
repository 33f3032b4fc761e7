#include "headloc/calib/capture.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "headloc/core/error.h"

namespace headloc {

void CaptureOptions::validate() const {
  require_option(still_px > 0, "capture.still_px", std::to_string(still_px), "> 0 pixels");
  require_option(still_frames >= 1, "capture.still_frames", std::to_string(still_frames), ">= 1");
  require_option(min_novelty_px >= 0, "capture.min_novelty_px", std::to_string(min_novelty_px),
                 ">= 0 pixels");
  require_option(target_views >= 3, "capture.target_views", std::to_string(target_views), ">= 3");
  require_option(coverage_cols >= 1, "capture.coverage_cols", std::to_string(coverage_cols),
                 ">= 1");
  require_option(coverage_rows >= 1, "capture.coverage_rows", std::to_string(coverage_rows),
                 ">= 1");
}

CoverageGrid::CoverageGrid(cv::Size image_size, int cols, int rows)
    : image_size_(image_size),
      cols_(cols),
      rows_(rows),
      cells_(static_cast<size_t>(cols * rows), 0) {
  assert(cols >= 1 && rows >= 1 && image_size.width > 0 && image_size.height > 0);
}

void CoverageGrid::add(const std::vector<cv::Point2f>& corners) {
  // floor, not truncation: a point just left of the image is outside, not in column 0.
  for (const auto& p : corners) {
    const int c = static_cast<int>(
        std::floor(p.x * static_cast<float>(cols_) / static_cast<float>(image_size_.width)));
    const int r = static_cast<int>(
        std::floor(p.y * static_cast<float>(rows_) / static_cast<float>(image_size_.height)));
    if (c >= 0 && c < cols_ && r >= 0 && r < rows_) cells_[static_cast<size_t>(r * cols_ + c)] = 1;
  }
}

double CoverageGrid::covered_fraction() const {
  return static_cast<double>(std::count(cells_.begin(), cells_.end(), 1)) /
         static_cast<double>(cells_.size());
}

bool CoverageGrid::covered(int col, int row) const {
  assert(col >= 0 && col < cols_ && row >= 0 && row < rows_);
  return cells_[static_cast<size_t>(row * cols_ + col)] != 0;
}

cv::Rect CoverageGrid::cell_rect(int col, int row) const {
  const int x0 = col * image_size_.width / cols_, x1 = (col + 1) * image_size_.width / cols_;
  const int y0 = row * image_size_.height / rows_, y1 = (row + 1) * image_size_.height / rows_;
  return {x0, y0, x1 - x0, y1 - y0};
}

std::string to_string(CaptureEvent event) {
  switch (event) {
    case CaptureEvent::kNoBoard:
      return "no board";
    case CaptureEvent::kMoving:
      return "moving";
    case CaptureEvent::kSettling:
      return "hold still";
    case CaptureEvent::kTooSimilar:
      return "move to a new pose";
    case CaptureEvent::kCaptured:
      return "captured";
  }
  return "?";
}

double mean_corner_distance(const std::vector<cv::Point2f>& a, const std::vector<cv::Point2f>& b) {
  assert(a.size() == b.size() && !a.empty());
  double sum = 0;
  for (size_t i = 0; i < a.size(); ++i) sum += cv::norm(a[i] - b[i]);
  return sum / static_cast<double>(a.size());
}

CaptureSession::CaptureSession(cv::Size image_size, const CaptureOptions& options)
    : options_(options),
      left_coverage_(image_size, options.coverage_cols, options.coverage_rows),
      right_coverage_(image_size, options.coverage_cols, options.coverage_rows) {
  options_.validate();
}

CaptureEvent CaptureSession::update(const std::optional<std::vector<cv::Point2f>>& left,
                                    const std::optional<std::vector<cv::Point2f>>& right,
                                    bool force) {
  if (!left || !right) {
    previous_left_.clear();
    previous_right_.clear();
    still_count_ = 0;
    return CaptureEvent::kNoBoard;
  }
  const bool have_previous =
      previous_left_.size() == left->size() && previous_right_.size() == right->size();
  const bool still = have_previous &&
                     mean_corner_distance(*left, previous_left_) <= options_.still_px &&
                     mean_corner_distance(*right, previous_right_) <= options_.still_px;
  previous_left_ = *left;
  previous_right_ = *right;
  still_count_ = still ? still_count_ + 1 : 0;
  auto keep = [&]() {
    views_.push_back({static_cast<long>(views_.size() + 1), *left, *right});
    left_coverage_.add(*left);
    right_coverage_.add(*right);
    still_count_ = 0;
    return CaptureEvent::kCaptured;
  };
  if (force) return keep();
  if (!still) return CaptureEvent::kMoving;
  if (still_count_ < options_.still_frames) return CaptureEvent::kSettling;
  for (const auto& v : views_)
    if (v.left.size() == left->size() &&
        mean_corner_distance(v.left, *left) < options_.min_novelty_px)
      return CaptureEvent::kTooSimilar;
  return keep();
}

}  // namespace headloc
