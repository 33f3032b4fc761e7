#include "headloc/track/roi.h"

#include <cmath>

#include "headloc/core/error.h"

namespace headloc {

void RoiOptions::validate() const {
  require_option(head_size_m > 0 && head_size_m <= 1, "tracking.head_size_m",
                 std::to_string(head_size_m), "(0, 1] metres");
  require_option(margin >= 1 && margin <= 10, "tracking.roi_margin", std::to_string(margin),
                 "1 to 10");
  require_option(full_search_every >= 1, "tracking.full_search_every",
                 std::to_string(full_search_every), ">= 1 frames");
}

cv::Rect predict_roi(const cv::Vec3d& p, const cv::Matx34d& P1, cv::Size image_size,
                     const RoiOptions& options) {
  if (!(p[2] > 0)) return {};
  const cv::Vec3d uvw = P1 * cv::Vec4d(p[0], p[1], p[2], 1.0);
  if (!(uvw[2] > 0)) return {};
  const double u = uvw[0] / uvw[2], v = uvw[1] / uvw[2];
  const double head_px = P1(0, 0) * options.head_size_m / p[2];
  const double side = head_px * roi_size_factor(p[2]) * options.margin;
  const cv::Rect2d box(u - side / 2, v - side / 2, side, side);
  const cv::Rect2d clipped = box & cv::Rect2d(0, 0, image_size.width, image_size.height);
  if (clipped.area() <= 0) return {};
  const int x0 = static_cast<int>(std::floor(clipped.x));
  const int y0 = static_cast<int>(std::floor(clipped.y));
  const int x1 = static_cast<int>(std::ceil(clipped.x + clipped.width));
  const int y1 = static_cast<int>(std::ceil(clipped.y + clipped.height));
  return cv::Rect(x0, y0, x1 - x0, y1 - y0) & cv::Rect(0, 0, image_size.width, image_size.height);
}

SearchPlan plan_search(const KalmanTracker& tracker, double dt_s, std::uint64_t frame_index,
                       const cv::Matx34d& P1, cv::Size image_size, const RoiOptions& options) {
  SearchPlan plan;
  if (tracker.lost() || frame_index % static_cast<std::uint64_t>(options.full_search_every) == 0)
    return plan;
  cv::Mat covered = cv::Mat::zeros(image_size, CV_8U);
  for (const Track& t : tracker.tracks()) {
    if (!t.confirmed) continue;
    const cv::Rect roi = predict_roi(t.predicted(dt_s), P1, image_size, options);
    if (roi.empty()) return plan;  // a confirmed track left the image: search everything
    plan.rois.push_back(roi);
    covered(roi).setTo(1);
  }
  plan.full_frame = false;
  plan.area_share =
      static_cast<double>(cv::countNonZero(covered)) / static_cast<double>(image_size.area());
  return plan;
}

}  // namespace headloc
