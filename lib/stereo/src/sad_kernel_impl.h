// The SAD row kernel (stereo-color-face-localization.txt eq. 6), included once per instruction set
// by sad_kernel_*.cc with SAD_KERNEL_NAME set. Plain loops over contiguous columns that the
// compiler vectorises; no intrinsics, so the same text serves every target.
//
// Layout: per row, costs are stored disparity-major, C[d][x], so that
//  - the column sums, the box sum over x and the left winner-take-all run over contiguous x;
//  - the right image's costs C_right(x_r, d) = C(x_r + d, d) are the same rows read at an offset,
//    so the left-right check reuses the left costs (no second matching pass).
// Costs are uint16: a window sum is at most B^2 * 255 = 57375 for B <= 15. Column sums are updated
// per row in modular arithmetic (add the entering row, subtract the leaving row), exact because the
// true sums are in range. Out-of-image right pixels read a replicated border; the costs they touch
// belong to (x, d) pairs whose window leaves the right image and are never used.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "sad_kernel.h"

namespace headloc::detail {
namespace {

constexpr uint16_t kMaxCost = std::numeric_limits<uint16_t>::max();

// right_pad[k] = right(y, k - D) for k >= D, right(y, 0) below: R(x - d) = right_pad[x + D - d].
inline void pad_row(const uint8_t* right_row, int width, int max_disparity, uint8_t* right_pad) {
  std::memset(right_pad, right_row[0], static_cast<size_t>(max_disparity));
  std::memcpy(right_pad + max_disparity, right_row, static_cast<size_t>(width));
}

// colsum[d][x] += sign * |L(x) - R(x - d)| for one image row.
template <bool kAdd>
inline void accumulate_row(const uint8_t* __restrict left_row, const uint8_t* __restrict right_pad,
                           int width, int max_disparity, uint16_t* __restrict colsum,
                           size_t colsum_step) {
  for (int d = 0; d < max_disparity; ++d) {
    const uint8_t* __restrict r = right_pad + max_disparity - d;
    uint16_t* __restrict c = colsum + static_cast<size_t>(d) * colsum_step;
    for (int x = 0; x < width; ++x) {
      const uint8_t a = left_row[x], b = r[x];
      const uint16_t diff = static_cast<uint16_t>(a > b ? a - b : b - a);
      c[x] = static_cast<uint16_t>(kAdd ? c[x] + diff : c[x] - diff);
    }
  }
}

// colsum[d][x] += |L_in(x) - R_in(x - d)| - |L_out(x) - R_out(x - d)|: one row enters the
// window, one leaves.
inline void slide_rows(const uint8_t* __restrict left_in, const uint8_t* __restrict right_in_pad,
                       const uint8_t* __restrict left_out, const uint8_t* __restrict right_out_pad,
                       int width, int max_disparity, uint16_t* __restrict colsum,
                       size_t colsum_step) {
  for (int d = 0; d < max_disparity; ++d) {
    const uint8_t* __restrict ri = right_in_pad + max_disparity - d;
    const uint8_t* __restrict ro = right_out_pad + max_disparity - d;
    uint16_t* __restrict c = colsum + static_cast<size_t>(d) * colsum_step;
    for (int x = 0; x < width; ++x) {
      const uint8_t a = left_in[x], b = ri[x], e = left_out[x], f = ro[x];
      const uint16_t in = static_cast<uint16_t>(a > b ? a - b : b - a);
      const uint16_t out = static_cast<uint16_t>(e > f ? e - f : f - e);
      c[x] = static_cast<uint16_t>(c[x] + in - out);
    }
  }
}

// cost[d][x] = sum_{k=-r..r} colsum[d][x + k] for x in [r, W - r), only where the window stays
// inside the right image (x - d - r >= 0). The sum over k is the outer loop so that the inner loop
// runs over contiguous x and vectorises; the row stays in L1.
inline void box_sum_rows(const uint16_t* __restrict colsum, size_t colsum_step, int width,
                         int max_disparity, int r, uint16_t* __restrict cost, size_t cost_step) {
  const int x_end = width - r;
  for (int d = 0; d < max_disparity; ++d) {
    const uint16_t* __restrict c = colsum + static_cast<size_t>(d) * colsum_step;
    uint16_t* __restrict out = cost + static_cast<size_t>(d) * cost_step;
    const int x_begin = d + r;
    for (int x = x_begin; x < x_end; ++x) out[x] = c[x - r];
    for (int k = -r + 1; k <= r; ++k) {
      const uint16_t* __restrict ck = c + k;
      for (int x = x_begin; x < x_end; ++x) out[x] = static_cast<uint16_t>(out[x] + ck[x]);
    }
  }
}

}  // namespace

void SAD_KERNEL_NAME(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                     const SadParams& params, int y_begin, int y_end, SadScratch& scratch,
                     const SadOutput& output) {
  const int width = left.cols;
  const int num_d = params.max_disparity;
  const int r = params.radius;
  scratch.ensure(width, num_d);
  uint16_t* colsum = scratch.colsum.ptr<uint16_t>();
  const size_t colsum_step = scratch.colsum.step1();
  uint16_t* cost = scratch.cost.ptr<uint16_t>();
  const size_t cost_step = scratch.cost.step1();
  uint8_t* pad_in = scratch.row_pad.ptr<uint8_t>(0);
  uint8_t* pad_out = scratch.row_pad.ptr<uint8_t>(1);
  uint16_t* best_cost = scratch.best.ptr<uint16_t>(0);
  uint16_t* best_d = scratch.best.ptr<uint16_t>(1);
  uint16_t* right_cost = scratch.best.ptr<uint16_t>(2);
  uint16_t* right_d = scratch.best.ptr<uint16_t>(3);
  uint16_t* second_cost = scratch.best.ptr<uint16_t>(4);

  // Column sums over the first window.
  scratch.colsum.setTo(0);
  for (int y = y_begin - r; y <= y_begin + r; ++y) {
    pad_row(right.ptr<uint8_t>(y), width, num_d, pad_in);
    accumulate_row<true>(left.ptr<uint8_t>(y), pad_in, width, num_d, colsum, colsum_step);
  }

  for (int y = y_begin; y < y_end; ++y) {
    if (y > y_begin) {
      pad_row(right.ptr<uint8_t>(y + r), width, num_d, pad_in);
      pad_row(right.ptr<uint8_t>(y - r - 1), width, num_d, pad_out);
      slide_rows(left.ptr<uint8_t>(y + r), pad_in, left.ptr<uint8_t>(y - r - 1), pad_out, width,
                 num_d, colsum, colsum_step);
    }
    box_sum_rows(colsum, colsum_step, width, num_d, r, cost, cost_step);

    // Winner-take-all, left reference: the smallest d among equal minima wins.
    const int x_end = width - r;
    std::fill(best_cost, best_cost + width, kMaxCost);
    std::fill(best_d, best_d + width, 0);
    for (int d = 0; d < num_d; ++d) {
      const uint16_t* __restrict c = cost + static_cast<size_t>(d) * cost_step;
      const uint16_t dd = static_cast<uint16_t>(d);
      for (int x = d + r; x < x_end; ++x) {
        const bool better = c[x] < best_cost[x];
        best_cost[x] = better ? c[x] : best_cost[x];
        best_d[x] = better ? dd : best_d[x];
      }
    }
    // Winner-take-all, right reference, from the same costs: C_right(xr, d) = C(xr + d, d).
    if (params.lr_tolerance >= 0) {
      std::fill(right_cost, right_cost + width, kMaxCost);
      std::fill(right_d, right_d + width, 0);
      for (int d = 0; d < num_d; ++d) {
        const uint16_t* __restrict c = cost + static_cast<size_t>(d) * cost_step + d;
        const uint16_t dd = static_cast<uint16_t>(d);
        for (int xr = r; xr < x_end - d; ++xr) {
          const bool better = c[xr] < right_cost[xr];
          right_cost[xr] = better ? c[xr] : right_cost[xr];
          right_d[xr] = better ? dd : right_d[xr];
        }
      }
    }
    // Uniqueness: the best cost among disparities more than one step from the winner.
    if (params.uniqueness > 0 || params.costs) {
      std::fill(second_cost, second_cost + width, kMaxCost);
      for (int d = 0; d < num_d; ++d) {
        const uint16_t* __restrict c = cost + static_cast<size_t>(d) * cost_step;
        for (int x = d + r; x < x_end; ++x) {
          const int gap = static_cast<int>(best_d[x]) - d;
          const bool far = gap > 1 || gap < -1;
          const bool better = far && c[x] < second_cost[x];
          second_cost[x] = better ? c[x] : second_cost[x];
        }
      }
    }

    const auto neighbours = [&](int x, int d) {
      return std::pair<float, float>(cost[static_cast<size_t>(d - 1) * cost_step + x],
                                     cost[static_cast<size_t>(d + 1) * cost_step + x]);
    };
    finish_row({best_d, best_cost, second_cost, right_d},
               interest.empty() ? nullptr : interest.ptr<uint8_t>(y), params, width, neighbours,
               output, y);
  }
}

}  // namespace headloc::detail
