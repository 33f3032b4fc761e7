#include "headloc/stereo/interpolation.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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

// mask[x] = 1 where p[x] is finite (|p[x]| < inf: 0 for +-inf and NaN, as std::isfinite), and
// 0 elsewhere; 16 pixels a step with SSE2 intrinsics.
void finite_row(const float* __restrict p, int n, uint8_t* __restrict mask) {
  int x = 0;
#if defined(__SSE2__)
  const __m128 abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7FFFFFFF));
  const __m128 inf = _mm_set1_ps(std::numeric_limits<float>::infinity());
  const auto four = [&](int i) {
    return _mm_castps_si128(_mm_cmplt_ps(_mm_and_ps(_mm_loadu_ps(p + i), abs_mask), inf));
  };
  for (; x + 16 <= n; x += 16) {
    const __m128i lo = _mm_packs_epi32(four(x), four(x + 4));
    const __m128i hi = _mm_packs_epi32(four(x + 8), four(x + 12));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(mask + x),
                     _mm_and_si128(_mm_packs_epi16(lo, hi), _mm_set1_epi8(1)));
  }
#endif
  for (; x < n; ++x) mask[x] = std::isfinite(p[x]) ? 1 : 0;
}

// The first x >= from with a[x] == want (want 0 or 1; the entries are 0 or 1), or n. a holds 8
// readable bytes after its n entries.
int next_equal(const uint8_t* a, int from, int n, uint8_t want) {
  const uint64_t flip = want != 0 ? 0 : 0x0101010101010101ULL;
  for (int x = from; x < n; x += 8) {
    uint64_t word;
    std::memcpy(&word, a + x, sizeof word);
    word ^= flip;  // the bytes equal to `want` become 1
    if (word != 0) return std::min(n, x + __builtin_ctzll(word) / 8);  // little endian
  }
  return n;
}

// fill_line along a row (step 1), the holes found from the row's finite mask a word at a time
// instead of a test and a branch per pixel: the same holes, filled by the same expressions.
void fill_row(float* p, int n, float smooth_gap, uint8_t* mask) {
  finite_row(p, n, mask);
  for (int begin = next_equal(mask, 0, n, 0); begin < n;) {
    const int end = next_equal(mask, begin, n, 1);  // hole is [begin, end)
    const bool has_left = begin > 0, has_right = end < n;
    if (!has_left && !has_right) return;  // nothing measured on this row
    const float left = has_left ? p[begin - 1] : 0.0f;
    const float right = has_right ? p[end] : 0.0f;
    if (has_left && has_right && std::abs(left - right) <= smooth_gap) {
      const float span = static_cast<float>(end - begin + 1);
      for (int i = begin; i < end; ++i)
        p[i] = left + (right - left) * static_cast<float>(i - begin + 1) / span;
    } else {
      const float value = has_left && has_right ? std::min(left, right) : (has_left ? left : right);
      for (int i = begin; i < end; ++i) p[i] = value;
    }
    begin = next_equal(mask, end, n, 0);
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
  // The rows' finite masks, kept per thread so that the engine's frames allocate nothing
  // (docs/stereo.md, "Memory").
  thread_local std::vector<uint8_t> mask;
  if (mask.size() < static_cast<size_t>(w) + 8) mask.resize(static_cast<size_t>(w) + 8);
  for (int y = 0; y < h; ++y) fill_row(filled.ptr<float>(y), w, options.smooth_gap_px, mask.data());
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
