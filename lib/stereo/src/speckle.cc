#include "headloc/stereo/speckle.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <utility>

#include <opencv2/calib3d.hpp>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "headloc/stereo/disparity.h"
#include "simd_clones.h"
#include "stage_kernels.h"

namespace headloc {
namespace {

// OpenCV's speckle filter works on 1/16 px fixed point; -16 marks invalid pixels.
constexpr int16_t kInvalidFixed = -16;

inline int16_t to_fixed(float d) {
  return d == kInvalidDisparity ? kInvalidFixed : static_cast<int16_t>(std::lround(d * 16.0f));
}

// to_fixed for a row, without the library call and in float, so that it vectorises 8 wide:
// measured disparities are >= 0, so lround(v) = floor(v + 0.5) = t + (v - t >= 0.5) with
// t = trunc(v), and v - t is exact in float (Sterbenz). v is clamped first so that +inf converts
// to an integer at all (those pixels are then marked invalid); disparities are below 1024, so
// v < 16384 and the clamp changes no measured value.
HEADLOC_AVX2_CLONES void to_fixed_row(const float* __restrict d, int n, int16_t* __restrict out) {
  int x = 0;
#if defined(__SSE2__)
  // The same operations 8 pixels a step with SSE2 intrinsics (GCC left the plain loop scalar, with
  // a branch on the clamp that mispredicts between measured and invalid pixels): min against the
  // clamp (no NaN in a disparity map), truncation, the rounding step from the exact remainder,
  // -16 where +inf, and a saturating pack (every value is within int16 already).
  const __m128 sixteen = _mm_set1_ps(16.0f), clamp = _mm_set1_ps(32767.0f);
  const __m128 half = _mm_set1_ps(0.5f), invalid = _mm_set1_ps(kInvalidDisparity);
  const __m128i invalid_fixed = _mm_set1_epi32(kInvalidFixed);
  const auto four = [&](const float* p) {
    const __m128 dv = _mm_loadu_ps(p);
    const __m128 v = _mm_min_ps(_mm_mul_ps(dv, sixteen), clamp);
    const __m128i t = _mm_cvttps_epi32(v);
    const __m128 up = _mm_cmpge_ps(_mm_sub_ps(v, _mm_cvtepi32_ps(t)), half);
    const __m128i q = _mm_sub_epi32(t, _mm_castps_si128(up));  // up is -1 where rounding up
    const __m128i bad = _mm_castps_si128(_mm_cmpeq_ps(dv, invalid));
    return _mm_or_si128(_mm_andnot_si128(bad, q), _mm_and_si128(bad, invalid_fixed));
  };
  for (; x + 8 <= n; x += 8)
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + x),
                     _mm_packs_epi32(four(d + x), four(d + x + 4)));
#endif
  for (; x < n; ++x) {
    const float v = std::min(d[x] * 16.0f, 32767.0f);
    const int t = static_cast<int>(v);
    const int q = t + (v - static_cast<float>(t) >= 0.5f ? 1 : 0);
    out[x] = d[x] == kInvalidDisparity ? kInvalidFixed : static_cast<int16_t>(q);
  }
}

// link[x] = 1 where both rows are valid at x and differ by at most max_diff.
HEADLOC_AVX2_CLONES void link_row(const int16_t* __restrict above, const int16_t* __restrict here,
                                  int n, int max_diff, uint8_t* __restrict link) {
  for (int x = 0; x < n; ++x) {
    const int a = above[x], b = here[x];
    const int diff = a > b ? a - b : b - a;
    link[x] = a != kInvalidFixed && b != kInvalidFixed && diff <= max_diff ? 1 : 0;
  }
}

// valid[x] = 1 where the pixel is valid; run_break[x] = 1 where no run continues into x from
// x - 1: x invalid, x - 1 invalid (or x = 0), or the two differ by more than max_diff.
HEADLOC_AVX2_CLONES void break_row(const int16_t* __restrict f, int n, int max_diff,
                                   uint8_t* __restrict valid, uint8_t* __restrict run_break) {
  if (n == 0) return;
  valid[0] = f[0] != kInvalidFixed ? 1 : 0;
  run_break[0] = 1;
  for (int x = 1; x < n; ++x) {
    const int a = f[x - 1], b = f[x];
    const int diff = a > b ? a - b : b - a;
    valid[x] = b != kInvalidFixed ? 1 : 0;
    run_break[x] = a == kInvalidFixed || b == kInvalidFixed || diff > max_diff ? 1 : 0;
  }
}

// join[x] = 1 where x is linked (link[x]) and x - 1 is not, or is linked to another pair of runs
// (run_above, run_here): the linked columns the union-find has to look at.
HEADLOC_AVX2_CLONES void join_row(const uint8_t* __restrict link, const int* __restrict run_above,
                                  const int* __restrict run_here, int n, uint8_t* __restrict join) {
  if (n == 0) return;
  join[0] = link[0];
  for (int x = 1; x < n; ++x) {
    const bool new_pair =
        link[x - 1] == 0 || run_above[x] != run_above[x - 1] || run_here[x] != run_here[x - 1];
    join[x] = static_cast<uint8_t>(link[x] & (new_pair ? 1 : 0));
  }
}

// The first x >= from with a[x] != 0; a holds 8 sentinel bytes of 1 after its n entries, so the
// word-wise scan stops at n at the latest.
inline int next_set(const uint8_t* a, int from, int n) {
  for (int x = from;; x += 8) {
    uint64_t word;
    std::memcpy(&word, a + x, sizeof word);
    if (word != 0) return std::min(n, x + __builtin_ctzll(word) / 8);  // little endian
  }
}

// The same on a bit mask (bit x % 16 of element x / 16) with its bits from n on set and 64 more
// bits of ones after it, 64 columns at a time.
inline int next_bit(const uint16_t* a, int from, int n) {
  int word = from >> 6;
  uint64_t bits = 0;
  std::memcpy(&bits, a + 4 * word, sizeof bits);
  bits &= ~uint64_t{0} << (from & 63);
  while (bits == 0) std::memcpy(&bits, a + 4 * ++word, sizeof bits);  // little endian
  return std::min(n, word * 64 + __builtin_ctzll(bits));
}

}  // namespace

void reference_filter_speckles(cv::Mat& disparity, int max_size, float range) {
  CV_Assert(disparity.type() == CV_32FC1);
  cv::Mat fixed_point(disparity.size(), CV_16SC1);
  for (int y = 0; y < disparity.rows; ++y)
    for (int x = 0; x < disparity.cols; ++x)
      fixed_point.at<int16_t>(y, x) = to_fixed(disparity.at<float>(y, x));
  cv::filterSpeckles(fixed_point, kInvalidFixed, max_size, static_cast<double>(range) * 16.0);
  for (int y = 0; y < disparity.rows; ++y)
    for (int x = 0; x < disparity.cols; ++x)
      if (fixed_point.at<int16_t>(y, x) == kInvalidFixed)
        disparity.at<float>(y, x) = kInvalidDisparity;
}

SpeckleFilter::SpeckleFilter() : kernels_(&detail::select_stage_kernels()) {}

int SpeckleFilter::find(int i) {
  while (parent_[static_cast<size_t>(i)] != i) {
    const int up = parent_[static_cast<size_t>(parent_[static_cast<size_t>(i)])];
    parent_[static_cast<size_t>(i)] = up;  // path halving
    i = up;
  }
  return i;
}

void SpeckleFilter::apply(cv::Mat& disparity, int max_size, float range) {
  CV_Assert(disparity.type() == CV_32FC1);
  const int w = disparity.cols, h = disparity.rows;
  // OpenCV compares |a - b| <= maxDiff on the fixed-point values with maxDiff = range * 16
  // truncated to an integer.
  const int max_diff = static_cast<int>(static_cast<double>(range) * 16.0);
  runs_.clear();
  parent_.clear();
  size_.clear();
  run_above_.assign(static_cast<size_t>(w), -1);
  run_here_.assign(static_cast<size_t>(w), -1);
  fixed_above_.assign(static_cast<size_t>(w), kInvalidFixed);
  fixed_here_.assign(static_cast<size_t>(w), kInvalidFixed);
  link_.assign(static_cast<size_t>(w), 0);
  valid_.assign(static_cast<size_t>(w) + 8, 1);
  run_break_.assign(static_cast<size_t>(w) + 8, 1);
  join_.assign(static_cast<size_t>(w) + 8, 1);
  // The fused row kernel (stage_kernels.h) where there is one, with bit masks, else the plain
  // loops below with byte masks.
  const detail::SpeckleRowFn fused = max_diff < 32767 ? kernels_->speckle_row : nullptr;
  const size_t elements = 4 * (static_cast<size_t>(w + 63) / 64 + 1);
  for (std::vector<uint16_t>* bits : {&valid_bits_, &break_bits_, &break_above_bits_, &join_bits_})
    bits->assign(elements, 0xFFFF);
  // Row y's runs from its masks: `next(mask, from)` finds the next set column (or w).
  const auto find_runs = [&](int y, const auto& next, const auto& valid, const auto& run_break) {
    // Horizontal runs of connected valid pixels: a run starts at a valid pixel and ends before
    // the next break (found a word at a time, not a pixel at a time with a branch that
    // mispredicts at every run's ends). Invalid pixels keep a stale run id: the links below only
    // read valid ones.
    for (int x = next(valid, 0); x < w;) {
      const int id = static_cast<int>(runs_.size());
      const int begin = x;
      x = next(run_break, x + 1);
      std::fill(run_here_.begin() + begin, run_here_.begin() + x, id);
      runs_.push_back({y, begin, x});
      parent_.push_back(id);
      size_.push_back(x - begin);
      x = next(valid, x);
    }
  };
  const auto join_runs = [&](const auto& next, const auto& join) {
    // Vertical links to the row above: the union-find on the columns where a pair of linked runs
    // begins (join_row, or the fused kernel's join); the others repeat the pair of the column
    // before them, so the unions are the same, in the same order, as over every linked column.
    // Consecutive pixels of the same pair of runs join once.
    int last_here = -1, last_above = -1;
    for (int c = next(join, 0); c < w; c = next(join, c + 1)) {
      const int a = run_above_[static_cast<size_t>(c)], b = run_here_[static_cast<size_t>(c)];
      if (a == last_above && b == last_here) continue;
      last_above = a, last_here = b;
      const int ra = find(a), rb = find(b);
      if (ra == rb) continue;
      const auto [big, small] = size_[static_cast<size_t>(ra)] >= size_[static_cast<size_t>(rb)]
                                    ? std::pair(ra, rb)
                                    : std::pair(rb, ra);
      parent_[static_cast<size_t>(small)] = big;
      size_[static_cast<size_t>(big)] += size_[static_cast<size_t>(small)];
    }
  };
  const auto next_byte = [&](const uint8_t* mask, int from) { return next_set(mask, from, w); };
  const auto next_in_bits = [&](const uint16_t* mask, int from) { return next_bit(mask, from, w); };
  for (int y = 0; y < h; ++y) {
    const float* d = disparity.ptr<float>(y);
    if (fused != nullptr) {
      fused(d, fixed_above_.data(), break_above_bits_.data(), w, max_diff, fixed_here_.data(),
            valid_bits_.data(), break_bits_.data(), join_bits_.data());
      find_runs(y, next_in_bits, valid_bits_.data(), break_bits_.data());
      join_runs(next_in_bits, join_bits_.data());
      std::swap(break_above_bits_, break_bits_);
    } else {
      to_fixed_row(d, w, fixed_here_.data());
      break_row(fixed_here_.data(), w, max_diff, valid_.data(), run_break_.data());
      find_runs(y, next_byte, valid_.data(), run_break_.data());
      link_row(fixed_above_.data(), fixed_here_.data(), w, max_diff, link_.data());
      join_row(link_.data(), run_above_.data(), run_here_.data(), w, join_.data());
      join_runs(next_byte, join_.data());
    }
    std::swap(run_above_, run_here_);
    std::swap(fixed_above_, fixed_here_);
  }
  for (size_t i = 0; i < runs_.size(); ++i) {
    if (size_[static_cast<size_t>(find(static_cast<int>(i)))] > max_size) continue;
    float* d = disparity.ptr<float>(runs_[i].y);
    for (int x = runs_[i].x_begin; x < runs_[i].x_end; ++x) d[x] = kInvalidDisparity;
  }
}

}  // namespace headloc
