#include "headloc/stereo/sad_reference.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <vector>

namespace headloc {

ReferenceSad reference_sad(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                           const DisparityOptions& o) {
  CV_Assert(left.type() == CV_8UC1 && right.type() == CV_8UC1 && left.size() == right.size());
  const int w = left.cols, h = left.rows, r = o.block / 2, n = o.max_disparity;
  ReferenceSad out;
  out.disparity.create(h, w, CV_32FC1);
  out.disparity.setTo(static_cast<double>(kInvalidDisparity));
  out.best_cost = cv::Mat::zeros(h, w, CV_16UC1);
  out.second_cost = cv::Mat::zeros(h, w, CV_16UC1);
  // C(x, y, d) = sum over the B x B window of |L(x', y') - R(x' - d, y')|, defined where the window
  // lies inside both images: r <= y < h - r, d + r <= x < w - r.
  const auto cost = [&](int x, int y, int d) {
    int s = 0;
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx)
        s += std::abs(left.at<uint8_t>(y + dy, x + dx) - right.at<uint8_t>(y + dy, x + dx - d));
    return s;
  };
  std::vector<int> c(static_cast<size_t>(w) * n);
  for (int y = r; y < h - r; ++y) {
    for (int x = r; x < w - r; ++x)
      for (int d = 0; d < n && d + r <= x; ++d) c[static_cast<size_t>(x) * n + d] = cost(x, y, d);
    const auto at = [&](int x, int d) { return c[static_cast<size_t>(x) * n + d]; };
    // Right reference: for right pixel xr the candidates are left pixels xr + d.
    std::vector<int> right_d(w, 0);
    for (int xr = r; xr < w - r; ++xr) {
      int best = 1 << 30;
      for (int d = 0; d < n && xr + d < w - r; ++d)
        if (at(xr + d, d) < best) best = at(xr + d, d), right_d[xr] = d;
    }
    for (int x = r; x < w - r; ++x) {
      const int d_max = std::min(n - 1, x - r);
      int best = 1 << 30, best_d = 0;
      for (int d = 0; d <= d_max; ++d)
        if (at(x, d) < best) best = at(x, d), best_d = d;
      int second = 65535;
      for (int d = 0; d <= d_max; ++d)
        if (std::abs(d - best_d) > 1) second = std::min(second, at(x, d));
      out.best_cost.at<uint16_t>(y, x) = static_cast<uint16_t>(best);
      out.second_cost.at<uint16_t>(y, x) = static_cast<uint16_t>(second);
      if (!interest.empty() && interest.at<uint8_t>(y, x) == 0) continue;
      if (o.left_right_check && std::abs(static_cast<float>(right_d[x - best_d]) -
                                         static_cast<float>(best_d)) > o.left_right_tolerance)
        continue;
      if (o.uniqueness > 0 &&
          static_cast<float>(second) < (1.0f + o.uniqueness) * static_cast<float>(best))
        continue;
      float value = static_cast<float>(best_d);
      if (o.subpixel && best_d > 0 && best_d < d_max) {
        const float c0 = static_cast<float>(best);
        const float cm = static_cast<float>(at(x, best_d - 1));
        const float cp = static_cast<float>(at(x, best_d + 1));
        const float denom = std::max(cm, cp) - c0;  // equiangular (V) fit, as the kernels
        if (denom > 0) value += std::clamp((cm - cp) / (2.0f * denom), -0.5f, 0.5f);
      }
      out.disparity.at<float>(y, x) = value;
    }
  }
  return out;
}

cv::Mat reference_sad_disparity(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                                const DisparityOptions& o) {
  return reference_sad(left, right, interest, o).disparity;
}

}  // namespace headloc
