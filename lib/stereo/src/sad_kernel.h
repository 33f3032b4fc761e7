// Internal: the row kernel of the SAD matcher, compiled once per instruction set
// (sad_kernel_generic.cc from the plain loops of sad_kernel_impl.h, sad_kernel_avx2.cc with
// intrinsics) and chosen at run time. The plain reference implementation is sad_reference.cc; tests
// check that every compiled variant agrees with it exactly.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <utility>

#include <opencv2/core.hpp>

namespace headloc::detail {

struct SadParams {
  int max_disparity;   // D: disparities 0..D-1
  int radius;          // r = (B - 1) / 2
  float lr_tolerance;  // < 0 disables the left-right check
  float uniqueness;    // 0 disables the uniqueness test
  bool subpixel;
  bool costs;  // also write the per-pixel best and second-best costs (SadOutput)
};

// What a band writes: rows [y_begin, y_end) of each map (H x W). disparity: CV_32FC1, +inf where
// rejected or without a full window. best_cost, second_cost (CV_16UC1, written when
// SadParams::costs): the winner's window SAD and the smallest SAD more than one disparity step
// from it (0xFFFF where no such candidate exists), at every pixel with a full window whether or
// not a check rejected it; 0 in the border columns without a window.
struct SadOutput {
  cv::Mat* disparity;
  cv::Mat* best_cost;
  cv::Mat* second_cost;
};

// Working memory of one band (one thread); sized by ensure().
struct SadScratch {
  cv::Mat colsum;   // CV_16UC1, D x W: column sums of |L - R| over the B rows of the window
  cv::Mat cost;     // CV_16UC1, D x W: window sums C(x, d) for the current row
  cv::Mat row_pad;  // CV_8UC1, 2 x (W + D + 1): padded right rows (generic kernel)
  cv::Mat rows;     // CV_8UC1, 5 x (W + 32): zero-padded image rows (AVX2 kernel)
  cv::Mat best;     // CV_16UC1, 5 x W: left best cost, left best d, right best cost,
                    // right best d, second-best cost (uniqueness)
  void ensure(int width, int max_disparity);
};

// Computes rows [y_begin, y_end) (r <= y_begin, y_end <= H - r) of out. left, right: CV_8UC1
// rectified images of the same size. interest: CV_8UC1 mask (0 = reject) or empty.
using SadBandFn = void (*)(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                           const SadParams& params, int y_begin, int y_end, SadScratch& scratch,
                           const SadOutput& out);

void sad_band_generic(const cv::Mat&, const cv::Mat&, const cv::Mat&, const SadParams&, int, int,
                      SadScratch&, const SadOutput&);
void sad_band_avx2(const cv::Mat&, const cv::Mat&, const cv::Mat&, const SadParams&, int, int,
                   SadScratch&, const SadOutput&);
void sad_band_avx512(const cv::Mat&, const cv::Mat&, const cv::Mat&, const SadParams&, int, int,
                     SadScratch&, const SadOutput&);

// Whether every grey level of rows [y0, y1) of the image is at most 127 (the vector kernels then
// slide their column sums with byte differences). Defined in sad_scratch.cc, compiled for the
// baseline instruction set: an inline copy in the AVX translation units could be the one the
// linker keeps for all.
bool rows_at_most_127(const cv::Mat& image, int y0, int y1);

// Calls band_rows(narrow, lr, second), each a std::bool_constant, so that the vector kernels get
// a band's options as template arguments of their row loop: narrow, every grey level the band's
// windows read (rows y_begin - r to y_end + r) is at most 127; lr, the left-right check; second,
// the second-best cost (uniqueness or the cost maps).
template <typename BandRows>
void with_band_options(const cv::Mat& left, const cv::Mat& right, const SadParams& prm, int y_begin,
                       int y_end, BandRows&& band_rows) {
  const int y0 = y_begin - prm.radius, y1 = y_end + prm.radius;
  const bool narrow = rows_at_most_127(left, y0, y1) && rows_at_most_127(right, y0, y1);
  const bool lr = prm.lr_tolerance >= 0, second = prm.uniqueness > 0 || prm.costs;
  const auto with_second = [&](auto n, auto l) {
    if (second)
      band_rows(n, l, std::true_type{});
    else
      band_rows(n, l, std::false_type{});
  };
  const auto with_lr = [&](auto n) {
    if (lr)
      with_second(n, std::true_type{});
    else
      with_second(n, std::false_type{});
  };
  if (narrow)
    with_lr(std::true_type{});
  else
    with_lr(std::false_type{});
}

// The columns r .. x_end - 1 of a row in the order both vector kernels take them: two at a time
// (pair(x, masked, next_masked): x and x + 1), one alone (single(x, masked)) where no partner is
// left; masked (std::true_type) for the columns before x_full, whose lanes need the search's mask.
// Instantiated with each kernel's own lambdas, so no code compiled for one instruction set is
// shared with another.
template <typename Pair, typename Single>
__attribute__((always_inline)) inline void for_each_column_pair(int r, int x_full, int x_end,
                                                                Pair&& pair, Single&& single) {
  int x = r;
  for (; x + 1 < x_full; x += 2) pair(x, std::true_type{}, std::true_type{});
  if (x < x_full) {
    if (x + 1 < x_end) {
      pair(x, std::true_type{}, std::false_type{});
      x += 2;
    } else {
      single(x++, std::true_type{});
    }
  }
  for (; x + 1 < x_end; x += 2) pair(x, std::false_type{}, std::false_type{});
  if (x < x_end) single(x, std::false_type{});
}

// One row's winner-take-all results, as every kernel produces them (arrays indexed by x; right_d
// by the right pixel).
struct RowWinners {
  const uint16_t* best_d;     // left winner d
  const uint16_t* best_cost;  // its cost
  const uint16_t* second;     // best cost more than one step from the winner (uniqueness or
                              // costs only)
  const uint16_t* right_d;    // right winner d (left-right check only)
};

// Row y's borders (+inf outside [r, W - r)) and, when SadParams::costs, its cost outputs (0 in
// the border columns); returns the disparity row. Part of finish_row. static: the generic, AVX2
// and AVX-512 files each keep their own copy (an inline one could be merged into one built for
// another instruction set).
static inline float* start_row_outputs(const RowWinners& w, const SadParams& p, int width,
                                       const SadOutput& o, int y) {
  const float inf = std::numeric_limits<float>::infinity();
  const int r = p.radius, x_end = width - r;
  float* out = o.disparity->ptr<float>(y);
  std::fill(out, out + r, inf);
  std::fill(out + x_end, out + width, inf);
  if (p.costs) {
    uint16_t* best = o.best_cost->ptr<uint16_t>(y);
    uint16_t* second = o.second_cost->ptr<uint16_t>(y);
    std::fill(best, best + width, 0);
    std::fill(second, second + width, 0);
    std::copy(w.best_cost + r, w.best_cost + x_end, best + r);
    std::copy(w.second + r, w.second + x_end, second + r);
  }
  return out;
}

// The checks and the sub-pixel step of the pixels [x_begin, x_end) of a row (within [r, W - r)),
// written to out (+inf where a check fails). neighbours(x, d) returns the costs at d - 1 and
// d + 1 as floats. The kernels' vector versions do the same float operations in the same order.
template <typename Neighbours>
inline void finish_pixels(const RowWinners& w, const uint8_t* keep, const SadParams& p,
                          Neighbours&& neighbours, float* out, int x_begin, int x_end) {
  const float inf = std::numeric_limits<float>::infinity();
  const int r = p.radius;
  for (int x = x_begin; x < x_end; ++x) {
    const int d = w.best_d[x];
    bool ok = keep == nullptr || keep[x] != 0;
    if (ok && p.lr_tolerance >= 0)
      ok = std::abs(static_cast<float>(w.right_d[x - d]) - static_cast<float>(d)) <= p.lr_tolerance;
    if (ok && p.uniqueness > 0)
      ok = static_cast<float>(w.second[x]) >=
           (1.0f + p.uniqueness) * static_cast<float>(w.best_cost[x]);
    if (!ok) {
      out[x] = inf;
      continue;
    }
    float value = static_cast<float>(d);
    const int d_max = std::min(p.max_disparity - 1, x - r);
    if (p.subpixel && d > 0 && d < d_max) {
      const float c0 = w.best_cost[x];
      const auto [cm, cp] = neighbours(x, d);
      // Equiangular (V-shaped) fit through the costs at d-1, d, d+1: the sub-pixel estimator that
      // matches SAD's cost shape (Shimizu & Okutomi 2001); a parabola pulls towards integers.
      const float denom = std::max(cm, cp) - c0;
      if (denom > 0) value += std::clamp((cm - cp) / (2.0f * denom), -0.5f, 0.5f);
    }
    out[x] = value;
  }
}

// The checks and the sub-pixel step shared by every kernel and by nothing else: writes row y of
// the outputs (+inf outside [r, W - r) and where a check fails).
template <typename Neighbours>
inline void finish_row(const RowWinners& w, const uint8_t* keep, const SadParams& p, int width,
                       Neighbours&& neighbours, const SadOutput& o, int y) {
  float* out = start_row_outputs(w, p, width, o, y);
  finish_pixels(w, keep, p, neighbours, out, p.radius, width - p.radius);
}

// The best variant this processor runs ("avx512", "avx2" or "generic"), or the one named by the
// environment variable HEADLOC_SIMD when it is set and supported.
SadBandFn select_sad_band(const char** name = nullptr);

}  // namespace headloc::detail
