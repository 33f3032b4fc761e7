#include "headloc/stereo/interpolation.h"

#include <algorithm>
#include <cmath>

namespace headloc {
namespace {

// Fills the +inf runs of one line (stride step between elements) in place.
void fill_line(float* p, int n, ptrdiff_t step, float smooth_gap) {
  int x = 0;
  while (x < n) {
    if (std::isfinite(p[x * step])) {
      ++x;
      continue;
    }
    const int begin = x;
    while (x < n && !std::isfinite(p[x * step])) ++x;
    const int end = x;  // hole is [begin, end)
    const bool has_left = begin > 0, has_right = end < n;
    if (!has_left && !has_right) return;  // nothing measured on this line
    const float left = has_left ? p[(begin - 1) * step] : 0.0f;
    const float right = has_right ? p[end * step] : 0.0f;
    if (has_left && has_right && std::abs(left - right) <= smooth_gap) {
      const float span = static_cast<float>(end - begin + 1);
      for (int i = begin; i < end; ++i)
        p[i * step] = left + (right - left) * static_cast<float>(i - begin + 1) / span;
    } else {
      const float value = has_left && has_right ? std::min(left, right) : (has_left ? left : right);
      for (int i = begin; i < end; ++i) p[i * step] = value;
    }
  }
}

}  // namespace

void fill_disparity_holes(const cv::Mat& measured, cv::Mat& filled,
                          const InterpolationOptions& options) {
  CV_Assert(measured.type() == CV_32FC1);
  measured.copyTo(filled);
  for (int y = 0; y < filled.rows; ++y)
    fill_line(filled.ptr<float>(y), filled.cols, 1, options.smooth_gap_px);
  const ptrdiff_t step = static_cast<ptrdiff_t>(filled.step1());
  for (int x = 0; x < filled.cols; ++x)
    fill_line(filled.ptr<float>(0) + x, filled.rows, step, options.smooth_gap_px);
}

}  // namespace headloc
