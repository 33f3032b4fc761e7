// The SAD row kernel with AVX2 intrinsics (compiled with -mavx2; chosen at run time). Same contract
// as the plain kernel of sad_kernel_impl.h and the reference; tests check all three agree exactly.
//
// Layout: pixel-major, C[x][j] with the disparity lanes reversed, j = Dp - 1 - d (Dp = D rounded
// up to 32). Then, for one x, the right pixels x - d of all lanes are the contiguous run
// x - Dp + 1 .. x, so
//  - the column sums of one x read one contiguous run of the right row (no reversed copy),
//  - the window sum along x is a running sum in registers, O(1) per cost whatever the block size:
//    acc(x) = acc(x - 1) + colsum[x + r] - colsum[x - r - 1], with colsum[x + r] slid by one row
//    in the same step,
//  - the right image's winner-take-all is a contiguous min-update of an array indexed by the
//    right pixel, and the left one a horizontal minimum (phminposuw) of the lanes.
// Costs are uint16 (B^2 * 255 <= 57375 for B <= 15); modular arithmetic keeps the running sums
// exact. Lanes outside the search (d >= D, or a window leaving the right image) are forced to
// 0xFFFF, above every real cost, and never win. For the signed compares of AVX2 the right
// winner-take-all biases costs by 0x8000, which maps unsigned order onto signed order.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "sad_kernel.h"

namespace headloc::detail {
namespace {

constexpr int kMaxPairs = 32;  // 32 pairs of 16 lanes = 1024 disparities

struct Rows {
  const uint8_t* left_in;   // the row entering the window (x indexed)
  const uint8_t* right_in;  // padded: right_in[k + Dp] = right(k), zeros for k < 0
  const uint8_t* left_out;  // the row leaving the window
  const uint8_t* right_out;
};

// colsum[x][j] += |Lin(x) - Rin(x - d)| - |Lout(x) - Rout(x - d)| for every lane of column x.
// Returns nothing; the updated lanes are also written back to memory.
template <int P>
inline void slide_column(const Rows& rows, int x, int pairs, uint16_t* column, __m256i* updated) {
  const __m256i a = _mm256_set1_epi8(static_cast<char>(rows.left_in[x]));
  const __m256i e = _mm256_set1_epi8(static_cast<char>(rows.left_out[x]));
  const int n = P > 0 ? P : pairs;
  for (int p = 0; p < n; ++p) {
    // Lanes j = 32p .. 32p + 31 see right pixels x - Dp + 1 + j: padded index x + 1 + 32p.
    const __m256i b =
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rows.right_in + x + 1 + 32 * p));
    const __m256i f =
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rows.right_out + x + 1 + 32 * p));
    const __m256i din = _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a));
    const __m256i dout = _mm256_or_si256(_mm256_subs_epu8(e, f), _mm256_subs_epu8(f, e));
    const __m256i delta_lo = _mm256_sub_epi16(_mm256_cvtepu8_epi16(_mm256_castsi256_si128(din)),
                                              _mm256_cvtepu8_epi16(_mm256_castsi256_si128(dout)));
    const __m256i delta_hi =
        _mm256_sub_epi16(_mm256_cvtepu8_epi16(_mm256_extracti128_si256(din, 1)),
                         _mm256_cvtepu8_epi16(_mm256_extracti128_si256(dout, 1)));
    __m256i* c = reinterpret_cast<__m256i*>(column) + 2 * p;
    const __m256i lo = _mm256_add_epi16(_mm256_load_si256(c), delta_lo);
    const __m256i hi = _mm256_add_epi16(_mm256_load_si256(c + 1), delta_hi);
    _mm256_store_si256(c, lo);
    _mm256_store_si256(c + 1, hi);
    updated[2 * p] = lo;
    updated[2 * p + 1] = hi;
  }
}

// kNearLanes[kNearCentre + k] = 0xFFFF for k = -1, 0, 1 and 0 elsewhere: read from
// kNearCentre - lane + j, it is the mask of the lanes j next to the winner's lane.
constexpr int kNearCentre = kMaxPairs * 32;
struct NearLanes {
  alignas(32) uint16_t mask[2 * kNearCentre + 16];
};
constexpr NearLanes make_near_lanes() {
  NearLanes t{};
  for (int k = -1; k <= 1; ++k) t.mask[kNearCentre + k] = 0xFFFF;
  return t;
}
constexpr NearLanes kNearLanes = make_near_lanes();

// The second-best cost: the winner's lane and its two neighbours (lane - 1 <= j < lane + 2) are
// forced to 0xFFFF (one unaligned load of the mask table per chunk), then a horizontal minimum.
__attribute__((always_inline)) inline uint16_t second_best(const __m256i* cost, int chunks,
                                                           int lane) {
  const uint16_t* near_mask = kNearLanes.mask + kNearCentre - lane;
  __m256i s = _mm256_set1_epi16(-1);
  for (int c = 0; c < chunks; ++c) {
    const __m256i near = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(near_mask + 16 * c));
    s = _mm256_min_epu16(s, _mm256_or_si256(cost[c], near));
  }
  const __m128i s8 = _mm_min_epu16(_mm256_castsi256_si128(s), _mm256_extracti128_si256(s, 1));
  return static_cast<uint16_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(s8)));
}

// Right winners: lane j is a candidate of right pixel rc/rd[j]; candidates arrive in increasing
// d, so a strict compare keeps the smallest d among equal costs (costs compared signed, biased).
// lane_d[c]: the disparities Dp - 1 - j of the lanes of chunk c (hoisted out of the pixel loop).
// Tried: the running minima in registers, shifted down one lane per pixel instead of reloaded
// from memory (no store-to-load forwarding across pixels): 5% more instructions and no faster
// (CPU time 0.69-0.72x StereoBM against 0.68-0.72x in the same runs).
__attribute__((always_inline)) inline void update_right_winners(const __m256i* cost, int chunks,
                                                                const __m256i* lane_d, int16_t* rc,
                                                                uint16_t* rd) {
  const __m256i bias = _mm256_set1_epi16(static_cast<int16_t>(0x8000));
  for (int c = 0; c < chunks; ++c) {
    const __m256i biased = _mm256_xor_si256(cost[c], bias);
    __m256i* pc = reinterpret_cast<__m256i*>(rc + 16 * c);
    __m256i* pd = reinterpret_cast<__m256i*>(rd + 16 * c);
    const __m256i old_cost = _mm256_loadu_si256(pc);
    const __m256i better = _mm256_cmpgt_epi16(old_cost, biased);
    _mm256_storeu_si256(pc, _mm256_min_epi16(old_cost, biased));
    _mm256_storeu_si256(pd, _mm256_blendv_epi8(_mm256_loadu_si256(pd), lane_d[c], better));
  }
}

template <int P>
void band(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest, const SadParams& prm,
          int y_begin, int y_end, SadScratch& scratch, const SadOutput& output) {
  const int width = left.cols;
  const int num_d = prm.max_disparity;
  const int r = prm.radius;
  const int pairs = P > 0 ? P : (num_d + 31) / 32;
  const int chunks = 2 * pairs;
  const int dp = 32 * pairs;  // padded disparity count
  const bool lr = prm.lr_tolerance >= 0;
  const bool want_second = prm.uniqueness > 0 || prm.costs;

  // Buffers: colsum (W x Dp), padded rows, per-pixel winners, right winners (indexed xr + Dp).
  if (scratch.colsum.rows != width || scratch.colsum.cols != dp)
    scratch.colsum.create(width, dp, CV_16UC1);
  const int row_len = width + dp + 64;
  if (scratch.rows.cols != row_len) {
    scratch.rows.create(5, row_len, CV_8UC1);
    scratch.rows.setTo(0);
  }
  if (scratch.best.cols != width + dp) scratch.best.create(7, width + dp, CV_16UC1);
  uint8_t* right_in = scratch.rows.ptr<uint8_t>(0);
  uint8_t* right_out = scratch.rows.ptr<uint8_t>(1);
  const uint8_t* zeros = scratch.rows.ptr<uint8_t>(4);
  uint16_t* best_d = scratch.best.ptr<uint16_t>(0);
  uint16_t* best_cost = scratch.best.ptr<uint16_t>(1);
  uint16_t* cost_minus = scratch.best.ptr<uint16_t>(2);
  uint16_t* cost_plus = scratch.best.ptr<uint16_t>(3);
  uint16_t* second = scratch.best.ptr<uint16_t>(4);
  int16_t* right_cost = reinterpret_cast<int16_t*>(scratch.best.ptr<uint16_t>(5)) + dp;
  uint16_t* right_d = scratch.best.ptr<uint16_t>(6) + dp;
  const auto pad_right = [&](int y, uint8_t* dst) {
    std::memcpy(dst + dp, right.ptr<uint8_t>(y), static_cast<size_t>(width));
  };

  alignas(32) uint16_t lanes[kMaxPairs * 32];
  alignas(32) uint16_t lane_index[kMaxPairs * 32];
  for (int j = 0; j < dp; ++j) lane_index[j] = static_cast<uint16_t>(j);
  __m256i lane_d[2 * kMaxPairs];
  for (int c = 0; c < chunks; ++c)
    lane_d[c] =
        _mm256_sub_epi16(_mm256_set1_epi16(static_cast<int16_t>(dp - 1)),
                         _mm256_load_si256(reinterpret_cast<const __m256i*>(lane_index) + c));
  __m256i acc[2 * kMaxPairs];
  __m256i fresh[2 * kMaxPairs];
  __m256i cost[2 * kMaxPairs] = {};
  const int x_end = width - r;

  // Column sums of the first window of the band: 2r rows now, the last one fused into the sweep.
  std::memset(scratch.colsum.data, 0, scratch.colsum.total() * sizeof(uint16_t));
  for (int y = y_begin - r; y < y_begin + r; ++y) {
    pad_right(y, right_in);
    const Rows rows{left.ptr<uint8_t>(y), right_in, zeros, zeros};
    for (int x = 0; x < width; ++x)
      slide_column<P>(rows, x, pairs, scratch.colsum.ptr<uint16_t>(x), fresh);
  }

  for (int y = y_begin; y < y_end; ++y) {
    const bool first = y == y_begin;
    pad_right(y + r, right_in);
    if (!first) pad_right(y - r - 1, right_out);
    const Rows rows{left.ptr<uint8_t>(y + r), right_in,
                    first ? zeros : left.ptr<uint8_t>(y - r - 1), first ? zeros : right_out};
    std::fill(right_cost - dp, right_cost + width, std::numeric_limits<int16_t>::max());
    std::fill(right_d - dp, right_d + width, 0);

    // Prologue: slide columns 0 .. 2r and sum them: the window of x = r.
    for (int c = 0; c < chunks; ++c) acc[c] = _mm256_setzero_si256();
    for (int x = 0; x <= 2 * r; ++x) {
      slide_column<P>(rows, x, pairs, scratch.colsum.ptr<uint16_t>(x), fresh);
      for (int c = 0; c < chunks; ++c) acc[c] = _mm256_add_epi16(acc[c], fresh[c]);
    }
    for (int x = r; x < x_end; ++x) {
      if (x > r) {
        slide_column<P>(rows, x + r, pairs, scratch.colsum.ptr<uint16_t>(x + r), fresh);
        const __m256i* old =
            reinterpret_cast<const __m256i*>(scratch.colsum.ptr<uint16_t>(x - r - 1));
        for (int c = 0; c < chunks; ++c)
          acc[c] = _mm256_sub_epi16(_mm256_add_epi16(acc[c], fresh[c]), _mm256_load_si256(old + c));
      }
      // Lanes j < first_valid are outside the search: d >= D, or x - d - r < 0.
      const int first_valid = std::max(dp - num_d, dp - 1 - (x - r));
      if (first_valid > 0) {
        const __m256i limit = _mm256_set1_epi16(static_cast<int16_t>(first_valid));
        for (int c = 0; c < chunks; ++c) {
          const __m256i j = _mm256_load_si256(reinterpret_cast<const __m256i*>(lane_index) + c);
          cost[c] = _mm256_or_si256(acc[c], _mm256_cmpgt_epi16(limit, j));
        }
      } else {
        for (int c = 0; c < chunks; ++c) cost[c] = acc[c];
      }
      // Left winner: the smallest d (largest lane) among the minimal costs.
      __m256i m = cost[0];
      for (int c = 1; c < chunks; ++c) m = _mm256_min_epu16(m, cost[c]);
      const __m128i m8 = _mm_min_epu16(_mm256_castsi256_si128(m), _mm256_extracti128_si256(m, 1));
      const uint16_t min_cost = static_cast<uint16_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(m8)));
      const __m256i mv = _mm256_set1_epi16(static_cast<int16_t>(min_cost));
      int lane = 0;
      for (int c = chunks - 1; c >= 0; --c) {
        const unsigned mask =
            static_cast<unsigned>(_mm256_movemask_epi8(_mm256_cmpeq_epi16(cost[c], mv)));
        if (mask != 0) {
          lane = 16 * c + (31 - __builtin_clz(mask)) / 2;
          break;
        }
      }
      const int d = dp - 1 - lane;
      best_d[x] = static_cast<uint16_t>(d);
      best_cost[x] = min_cost;
      for (int c = 0; c < chunks; ++c)
        _mm256_store_si256(reinterpret_cast<__m256i*>(lanes) + c, cost[c]);
      cost_minus[x] = lane + 1 < dp ? lanes[lane + 1] : 0xFFFF;  // d - 1
      cost_plus[x] = lane > 0 ? lanes[lane - 1] : 0xFFFF;        // d + 1
      if (want_second) second[x] = second_best(cost, chunks, lane);
      // Right winners: lane j is a candidate of right pixel x - dp + 1 + j.
      if (lr)
        update_right_winners(cost, chunks, lane_d, right_cost + x - dp + 1, right_d + x - dp + 1);
    }

    const auto neighbours = [&](int x, int) {
      return std::pair<float, float>(cost_minus[x], cost_plus[x]);
    };
    finish_row({best_d, best_cost, second, right_d},
               interest.empty() ? nullptr : interest.ptr<uint8_t>(y), prm, width, neighbours,
               output, y);
  }
}

}  // namespace

void sad_band_avx2(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                   const SadParams& p, int y_begin, int y_end, SadScratch& scratch,
                   const SadOutput& disparity) {
  switch ((p.max_disparity + 31) / 32) {
    case 1:
      return band<1>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 2:
      return band<2>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 3:
      return band<3>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 4:
      return band<4>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    default:
      return band<0>(left, right, interest, p, y_begin, y_end, scratch, disparity);
  }
}

}  // namespace headloc::detail
