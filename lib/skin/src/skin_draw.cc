// Pictures for people: the ROC plot and the mask overlay.
#include <algorithm>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_training.h"

namespace headloc {

cv::Mat draw_roc(const std::vector<SkinRocCurve>& curves, const std::vector<SkinRocMark>& marks,
                 int size_px) {
  require_option(size_px >= 200 && size_px <= 4000, "size_px", std::to_string(size_px),
                 "200..4000");
  const int margin = size_px / 10;
  const int plot = size_px - 2 * margin;
  cv::Mat img(size_px, size_px, CV_8UC3, cv::Scalar(255, 255, 255));
  auto at = [&](double fpr, double tpr) {
    return cv::Point(margin + static_cast<int>(std::lround(fpr * plot)),
                     margin + plot - static_cast<int>(std::lround(tpr * plot)));
  };
  const double font = size_px / 1400.0;
  for (int i = 0; i <= 10; ++i) {
    const double v = i / 10.0;
    const cv::Scalar grid(225, 225, 225);
    cv::line(img, at(v, 0), at(v, 1), grid, 1);
    cv::line(img, at(0, v), at(1, v), grid, 1);
    char buf[8];
    std::snprintf(buf, sizeof buf, "%.1f", v);
    cv::putText(img, buf, at(v, 0) + cv::Point(-12, 18), cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::putText(img, buf, at(0, v) + cv::Point(-36, 5), cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::rectangle(img, at(0, 1), at(1, 0), cv::Scalar(0, 0, 0), 1);
  cv::line(img, at(0, 0), at(1, 1), cv::Scalar(180, 180, 180), 1, cv::LINE_AA);
  cv::putText(img, "false-positive rate (pixels)", at(0.3, 0) + cv::Point(0, 40),
              cv::FONT_HERSHEY_SIMPLEX, 1.2 * font, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, "true-positive rate", cv::Point(8, margin - 14), cv::FONT_HERSHEY_SIMPLEX,
              1.2 * font, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  int legend_y = margin + plot - 16 * static_cast<int>(curves.size() + marks.size()) - 10;
  const int legend_x = at(0.42, 0).x;
  for (const SkinRocCurve& c : curves) {
    std::vector<cv::Point> pts{at(0, 0)};
    for (const SkinRocPoint& p : c.points) pts.push_back(at(p.rates.fpr(), p.rates.tpr()));
    pts.push_back(at(1, 1));
    cv::polylines(img, pts, false, c.color, 2, cv::LINE_AA);
    cv::line(img, {legend_x, legend_y - 4}, {legend_x + 24, legend_y - 4}, c.color, 2);
    cv::putText(img, c.label, {legend_x + 30, legend_y}, cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    legend_y += 16;
  }
  for (const SkinRocMark& m : marks) {
    const cv::Point p = at(m.rates.fpr(), m.rates.tpr());
    cv::circle(img, p, 6, m.color, 2, cv::LINE_AA);
    cv::circle(img, {legend_x + 12, legend_y - 4}, 5, m.color, 2, cv::LINE_AA);
    cv::putText(img, m.label, {legend_x + 30, legend_y}, cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    legend_y += 16;
  }
  return img;
}

cv::Mat draw_skin_overlay(const cv::Mat& bgr, const cv::Mat& mask) {
  if (bgr.type() != CV_8UC3 || mask.type() != CV_8UC1 || bgr.size() != mask.size())
    throw Error("skin overlay: expected a BGR photo and a same-size mask, got " + describe(bgr) +
                " and " + describe(mask));
  cv::Mat out = bgr.clone();
  const cv::Vec3b tint(255, 0, 255);  // magenta: rare in photos, visible on skin
  for (int y = 0; y < out.rows; ++y) {
    cv::Vec3b* o = out.ptr<cv::Vec3b>(y);
    const uint8_t* m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < out.cols; ++x)
      if (m[x])
        for (int c = 0; c < 3; ++c) o[x][c] = static_cast<uint8_t>((o[x][c] + tint[c]) / 2);
  }
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::drawContours(out, contours, -1, cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
  return out;
}

}  // namespace headloc
