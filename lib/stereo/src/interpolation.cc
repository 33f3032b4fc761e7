#include "headloc/stereo/interpolation.h"

#include <algorithm>
#include <cmath>

#include "simd_clones.h"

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

// Rows [begin, end) (all holes) from the rows above and below, as fill_line does along each column:
// the same expressions in the same order, so the values are bit for bit those of the column pass.
HEADLOC_AVX2_CLONES void fill_rows(cv::Mat& filled, int begin, int end, float smooth_gap) {
  const int w = filled.cols;
  const float* __restrict above = begin > 0 ? filled.ptr<float>(begin - 1) : nullptr;
  const float* __restrict below = end < filled.rows ? filled.ptr<float>(end) : nullptr;
  const float span = static_cast<float>(end - begin + 1);
  for (int y = begin; y < end; ++y) {
    float* __restrict out = filled.ptr<float>(y);
    if (above == nullptr || below == nullptr) {
      std::copy(above ? above : below, (above ? above : below) + w, out);
      continue;
    }
    const float t = static_cast<float>(y - begin + 1);
    for (int x = 0; x < w; ++x) {
      const float a = above[x], b = below[x];
      out[x] = std::abs(a - b) <= smooth_gap ? a + (b - a) * t / span : std::min(a, b);
    }
  }
}

}  // namespace

// After the row pass every row is either fully measured or fully a hole (fill_line leaves only
// lines without any measurement untouched), so the holes of every column are the same runs of
// empty rows: the column pass becomes a pass over those rows, contiguous in memory.
void fill_disparity_holes(const cv::Mat& measured, cv::Mat& filled,
                          const InterpolationOptions& options) {
  CV_Assert(measured.type() == CV_32FC1);
  measured.copyTo(filled);
  const int h = filled.rows, w = filled.cols;
  if (w == 0 || h == 0) return;
  for (int y = 0; y < h; ++y) fill_line(filled.ptr<float>(y), w, 1, options.smooth_gap_px);
  const auto empty = [&](int y) { return !std::isfinite(filled.ptr<float>(y)[0]); };
  int y = 0;
  while (y < h) {
    if (!empty(y)) {
      ++y;
      continue;
    }
    const int begin = y;
    while (y < h && empty(y)) ++y;
    if (begin == 0 && y == h) return;  // nothing measured at all
    fill_rows(filled, begin, y, options.smooth_gap_px);
  }
}

void reference_fill_disparity_holes(const cv::Mat& measured, cv::Mat& filled,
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
