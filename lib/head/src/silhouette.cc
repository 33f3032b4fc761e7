#include "headloc/head/silhouette.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "headloc/head/head_locator.h"

namespace headloc {

SilhouetteGeometry silhouette_geometry(const HeadLocatorOptions& o) {
  const double ww = o.window_scale * o.head_width_m, wh = o.window_scale * o.head_height_m;
  const double margin_top = (wh - 0.8 * o.head_height_m) / 2.0 - 0.1 * o.head_height_m;
  SilhouetteGeometry g;
  g.ellipse_cx = 0.5;
  g.ellipse_rx = 0.5 * o.head_width_m / ww;
  g.ellipse_ry = 0.4 * o.head_height_m / wh;
  g.ellipse_cy = (std::max(margin_top, 0.0) + 0.1 * o.head_height_m) / wh + g.ellipse_ry;
  g.neck_half_width = 0.25 * o.head_width_m / ww;
  g.neck_top = g.ellipse_cy + 0.6 * g.ellipse_ry;
  return g;
}

std::vector<ModelRect> silhouette_rects(int w, int h, const HeadLocatorOptions& o) {
  const SilhouetteGeometry g = silhouette_geometry(o);
  const int band = std::max(1, (h + o.max_model_bands - 1) / o.max_model_bands);
  std::vector<ModelRect> rects;
  for (int y0 = 0; y0 < h; y0 += band) {
    const int y1 = std::min(h, y0 + band);
    const double yc = (0.5 * (y0 + y1)) / h;  // band middle, window fraction
    double half = 0;                          // half run, window-width fraction
    const double dy = (yc - g.ellipse_cy) / g.ellipse_ry;
    if (std::abs(dy) < 1.0) half = g.ellipse_rx * std::sqrt(1.0 - dy * dy);
    if (yc >= g.neck_top) half = std::max(half, g.neck_half_width);
    if (half <= 0) continue;
    const int x0 = std::clamp(static_cast<int>(std::lround((0.5 - half) * w)), 0, w);
    const int x1 = std::clamp(static_cast<int>(std::lround((0.5 + half) * w)), 0, w);
    if (x1 <= x0) continue;
    if (!rects.empty() && rects.back().x0 == x0 && rects.back().x1 == x1 && rects.back().y1 == y0) {
      rects.back().y1 = y1;
    } else {
      rects.push_back({x0, y0, x1, y1});
    }
  }
  return rects;
}

double pearson_binary(double s_i, double s_m, double s_im, double n) {
  if (n <= 0) return 0.0;
  const double var_i = s_i - s_i * s_i / n, var_m = s_m - s_m * s_m / n;
  if (var_i <= 1e-9 || var_m <= 1e-9) return 0.0;
  return (s_im - s_i * s_m / n) / std::sqrt(var_i * var_m);
}

double model_correlation(const cv::Mat& integral, double unit, const std::vector<ModelRect>& model,
                         int x, int y, double s_i, int n) {
  double s_im = 0, s_m = 0;
  for (const ModelRect& r : model) {
    int a = 0;
    s_im += box_sum(integral, x + r.x0, y + r.y0, x + r.x1, y + r.y1, &a);
    s_m += a;
  }
  return pearson_binary(s_i, s_m, s_im / unit, n);
}

InsideModel InsideModel::of(const std::vector<ModelRect>& model, int width, int height,
                            const cv::Mat& integral) {
  CV_Assert(integral.type() == CV_32SC1);
  InsideModel m;
  const int stride = static_cast<int>(integral.step1());
  int area = 0;
  for (const ModelRect& r : model) {
    m.corners.push_back(
        {r.y1 * stride + r.x1, r.y1 * stride + r.x0, r.y0 * stride + r.x1, r.y0 * stride + r.x0});
    area += (r.x1 - r.x0) * (r.y1 - r.y0);
  }
  m.s_m = static_cast<double>(area);
  m.n = static_cast<double>(width * height);
  m.var_m = m.s_m - m.s_m * m.s_m / m.n;  // pearson_binary's
  return m;
}

double model_correlation_inside(const cv::Mat& integral, double unit, const InsideModel& model,
                                int x, int y, double s_i) {
  const int* base = integral.ptr<int>(y) + x;
  long long s_im = 0;
  for (const std::array<int, 4>& c : model.corners)
    s_im += base[c[0]] - base[c[1]] - base[c[2]] + base[c[3]];
  // pearson_binary(s_i, s_m, s_im / unit, n), its operations in its order.
  const double n = model.n, s_m = model.s_m;
  if (n <= 0) return 0.0;
  const double var_i = s_i - s_i * s_i / n;
  if (var_i <= 1e-9 || model.var_m <= 1e-9) return 0.0;
  return (static_cast<double>(s_im) / unit - s_i * s_m / n) / std::sqrt(var_i * model.var_m);
}

cv::Mat head_silhouette(int width, int height, const HeadLocatorOptions& options) {
  cv::Mat m = cv::Mat::zeros(height, width, CV_8UC1);
  for (const ModelRect& r : silhouette_rects(width, height, options)) {
    m(cv::Rect(r.x0, r.y0, r.x1 - r.x0, r.y1 - r.y0)).setTo(1);
  }
  return m;
}

double integral_correlation(const cv::Mat& slice, int x, int y, int width, int height,
                            const HeadLocatorOptions& options) {
  assert(slice.type() == CV_8UC1);
  cv::Mat integral;
  cv::integral(slice != 0, integral, CV_32S);  // 0 / 255
  int n = 0;
  const double s_i = box_sum(integral, x, y, x + width, y + height, &n) / 255.0;
  return model_correlation(integral, 255.0, silhouette_rects(width, height, options), x, y, s_i, n);
}

double reference_correlation(const cv::Mat& slice_window, const cv::Mat& model) {
  assert(slice_window.size() == model.size());
  double s_i = 0, s_m = 0, s_im = 0, s_ii = 0, s_mm = 0;
  const double n = static_cast<double>(model.total());
  for (int y = 0; y < model.rows; ++y) {
    for (int x = 0; x < model.cols; ++x) {
      const double i = slice_window.at<std::uint8_t>(y, x) ? 1.0 : 0.0;
      const double mm = model.at<std::uint8_t>(y, x) ? 1.0 : 0.0;
      s_i += i;
      s_m += mm;
      s_im += i * mm;
      s_ii += i * i;
      s_mm += mm * mm;
    }
  }
  const double var_i = s_ii - s_i * s_i / n, var_m = s_mm - s_m * s_m / n;
  if (var_i <= 1e-9 || var_m <= 1e-9) return 0.0;
  return (s_im - s_i * s_m / n) / std::sqrt(var_i * var_m);
}

}  // namespace headloc
