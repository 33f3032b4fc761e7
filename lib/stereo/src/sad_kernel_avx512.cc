// The SAD row kernel with AVX-512 (BW, VL; compiled with -mavx512bw -mavx512vl, chosen at run time
// where the processor has them). The layout and the order of every step are those of the AVX2
// kernel (sad_kernel_avx2.cc, which explains them): pixel-major costs C[x][j], j = Dp - 1 - d,
// here in chunks of 32 16-bit lanes (Dp = D rounded up to 32), column sums slid one row at a time,
// a running window sum along x, a horizontal minimum for the left winner and a min-update of an
// array indexed by the right pixel for the right winners. Same contract as the plain kernel and
// the reference; tests check all of them agree exactly.
//
// What AVX-512 changes besides the width: unsigned 16-bit compares exist (no bias for the right
// winners), the right winners' d are written under a compare mask, and the lanes next to the
// winner and those outside the search are masked with mask registers.
// GCC 12 reports the self-initialised "undefined" operands inside its AVX-512 intrinsics
// (_mm512_undefined_epi32 and the like) as -Wmaybe-uninitialized at every use.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>

#include "sad_kernel.h"

namespace headloc::detail {
namespace {

constexpr int kMaxChunks = 32;  // 32 chunks of 32 lanes = 1024 disparities

// See sad_kernel_avx2.cc (kRightCopies): the right winners in copies, the n-th update of a row
// (a pair of pixels or a lone one) updating copy n % kRightCopies, so that an update's loads do
// not overlap the previous update's stores.
constexpr int kRightCopies = 2;

struct Rows {
  const uint8_t* left_in;   // the row entering the window (x indexed)
  const uint8_t* right_in;  // padded: right_in[k + Dp] = right(k), zeros for k < 0
  const uint8_t* left_out;  // the row leaving the window
  const uint8_t* right_out;
};

// colsum[x][j] += |Lin(x) - Rin(x - d)| - |Lout(x) - Rout(x - d)| for every lane of column x; the
// updated chunks are also returned in `updated`.
// kNarrow: every grey level of both images is at most 127 (checked per band), so the difference
// of the two absolute differences fits a signed byte: one byte subtraction and one sign extension
// instead of two zero extensions and a 16-bit subtraction. Exact: the sums are modular either way.
template <int P, bool kNarrow>
inline void slide_column(const Rows& rows, int x, int chunks, uint16_t* column, __m512i* updated) {
  const __m256i a = _mm256_set1_epi8(static_cast<char>(rows.left_in[x]));
  const __m256i e = _mm256_set1_epi8(static_cast<char>(rows.left_out[x]));
  const int n = P > 0 ? P : chunks;
  for (int c = 0; c < n; ++c) {
    // Lanes j = 32c .. 32c + 31 see right pixels x - Dp + 1 + j: padded index x + 1 + 32c.
    const __m256i b =
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rows.right_in + x + 1 + 32 * c));
    const __m256i f =
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(rows.right_out + x + 1 + 32 * c));
    __m512i delta;
    if constexpr (kNarrow) {
      // Grey levels <= 127: the differences fit signed bytes, |a - b| = abs(a - b).
      const __m256i din = _mm256_abs_epi8(_mm256_sub_epi8(a, b));
      const __m256i dout = _mm256_abs_epi8(_mm256_sub_epi8(e, f));
      delta = _mm512_cvtepi8_epi16(_mm256_sub_epi8(din, dout));
    } else {
      const __m256i din = _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a));
      const __m256i dout = _mm256_or_si256(_mm256_subs_epu8(e, f), _mm256_subs_epu8(f, e));
      delta = _mm512_sub_epi16(_mm512_cvtepu8_epi16(din), _mm512_cvtepu8_epi16(dout));
    }
    uint16_t* p = column + 32 * c;
    const __m512i sum = _mm512_add_epi16(_mm512_loadu_si512(p), delta);
    _mm512_storeu_si512(p, sum);
    updated[c] = sum;
  }
}

constexpr int kNearCentre = kMaxChunks * 32;
struct NearLanes {
  alignas(64) uint16_t mask[2 * kNearCentre + 32];
};
constexpr NearLanes make_near_lanes() {
  NearLanes t{};
  for (int k = -1; k <= 1; ++k) t.mask[kNearCentre + k] = 0xFFFF;
  return t;
}
constexpr NearLanes kNearLanes = make_near_lanes();

// The minimum of the 32 lanes of v.
__attribute__((always_inline)) inline uint16_t horizontal_min(__m512i v) {
  const __m256i m16 = _mm256_min_epu16(_mm512_castsi512_si256(v), _mm512_extracti64x4_epi64(v, 1));
  const __m128i m8 = _mm_min_epu16(_mm256_castsi256_si128(m16), _mm256_extracti128_si256(m16, 1));
  return static_cast<uint16_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(m8)));
}

// The second-best cost: the winner's lane and its two neighbours forced to 0xFFFF, then the
// minimum.
__attribute__((always_inline)) inline uint16_t second_best(const __m512i* cost, int chunks,
                                                           int lane) {
  const uint16_t* near_mask = kNearLanes.mask + kNearCentre - lane;
  __m512i s = _mm512_set1_epi16(-1);
  for (int c = 0; c < chunks; ++c)
    s = _mm512_min_epu16(s, _mm512_or_si512(cost[c], _mm512_loadu_si512(near_mask + 32 * c)));
  return horizontal_min(s);
}

// Right winners: lane j is a candidate of right pixel rc/rd[j]; candidates arrive in increasing
// d, so a strict compare keeps the smallest d among equal costs.
__attribute__((always_inline)) inline void update_right_winners(const __m512i* cost, int chunks,
                                                                const __m512i* lane_d, uint16_t* rc,
                                                                uint16_t* rd) {
  for (int c = 0; c < chunks; ++c) {
    uint16_t* pc = rc + 32 * c;
    uint16_t* pd = rd + 32 * c;
    const __m512i old_cost = _mm512_loadu_si512(pc);
    const __mmask32 better = _mm512_cmplt_epu16_mask(cost[c], old_cost);
    _mm512_storeu_si512(pc, _mm512_min_epu16(old_cost, cost[c]));
    _mm512_storeu_si512(pd, _mm512_mask_mov_epi16(_mm512_loadu_si512(pd), better, lane_d[c]));
  }
}

// The right winners of two neighbouring pixels x (costs a) and x + 1 (costs b) in one update of
// memory, as in the AVX2 kernel (update_right_winners_pair there): b moved up one lane (one
// two-source permute per chunk) and merged with a in registers, a winning ties; b's last lane
// (d = 0) is the first candidate of right pixel x + 1.
__attribute__((always_inline)) inline void update_right_winners_pair(const __m512i* a,
                                                                     const __m512i* b, int chunks,
                                                                     const __m512i* lane_d,
                                                                     const __m512i* lane_d_next,
                                                                     uint16_t* rc, uint16_t* rd) {
  // Lane 0 from lane 31 of the first source (the chunk before), lane i from lane i - 1 of the
  // second.
  const __m512i up_one =
      _mm512_set_epi16(62, 61, 60, 59, 58, 57, 56, 55, 54, 53, 52, 51, 50, 49, 48, 47, 46, 45, 44,
                       43, 42, 41, 40, 39, 38, 37, 36, 35, 34, 33, 32, 31);
  __m512i prev = _mm512_set1_epi16(-1);
  for (int c = 0; c < chunks; ++c) {
    const __m512i moved = _mm512_permutex2var_epi16(prev, up_one, b[c]);
    prev = b[c];
    const __m512i merged = _mm512_min_epu16(a[c], moved);
    const __mmask32 from_b = _mm512_cmplt_epu16_mask(moved, a[c]);
    const __m512i merged_d = _mm512_mask_mov_epi16(lane_d[c], from_b, lane_d_next[c]);
    uint16_t* pc = rc + 32 * c;
    uint16_t* pd = rd + 32 * c;
    const __m512i old_cost = _mm512_loadu_si512(pc);
    const __mmask32 better = _mm512_cmplt_epu16_mask(merged, old_cost);
    _mm512_storeu_si512(pc, _mm512_min_epu16(old_cost, merged));
    _mm512_storeu_si512(pd, _mm512_mask_mov_epi16(_mm512_loadu_si512(pd), better, merged_d));
  }
  const int dp = 32 * chunks;
  rc[dp] = static_cast<uint16_t>(_mm_extract_epi16(_mm512_extracti32x4_epi32(prev, 3), 7));
  rd[dp] = 0;
}

struct BandShape {
  int width, num_d, r, chunks, dp;
  bool lr;           // the left-right check needs the right winners
  bool want_second;  // uniqueness or the cost outputs need the second-best cost
};

template <int P>
BandShape band_shape(int width, const SadParams& prm) {
  const int chunks = P > 0 ? P : (prm.max_disparity + 31) / 32;
  return {.width = width,
          .num_d = prm.max_disparity,
          .r = prm.radius,
          .chunks = chunks,
          .dp = 32 * chunks,
          .lr = prm.lr_tolerance >= 0,
          .want_second = prm.uniqueness > 0 || prm.costs};
}

struct BandBuffers {
  uint8_t* right_in;
  uint8_t* right_out;
  const uint8_t* zeros;
  uint16_t* best_d;
  uint16_t* best_cost;
  uint16_t* cost_minus;  // the winner's cost at d - 1
  uint16_t* cost_plus;   // and at d + 1
  uint16_t* second;
  uint16_t* right_cost[kRightCopies];  // indexed by the right pixel, from -Dp
  uint16_t* right_d[kRightCopies];     // copy 0 holds the merged winners
};

BandBuffers band_buffers(const BandShape& b, SadScratch& scratch) {
  if (scratch.colsum.rows != b.width || scratch.colsum.cols != b.dp)
    scratch.colsum.create(b.width, b.dp, CV_16UC1);
  const int row_len = b.width + b.dp + 64;
  if (scratch.rows.cols != row_len) {
    scratch.rows.create(5, row_len, CV_8UC1);
    scratch.rows.setTo(0);
  }
  if (scratch.best.cols != b.width + b.dp)
    scratch.best.create(5 + 2 * kRightCopies, b.width + b.dp, CV_16UC1);
  BandBuffers buf{scratch.rows.ptr<uint8_t>(0),
                  scratch.rows.ptr<uint8_t>(1),
                  scratch.rows.ptr<uint8_t>(4),
                  scratch.best.ptr<uint16_t>(0),
                  scratch.best.ptr<uint16_t>(1),
                  scratch.best.ptr<uint16_t>(2),
                  scratch.best.ptr<uint16_t>(3),
                  scratch.best.ptr<uint16_t>(4),
                  {},
                  {}};
  for (int k = 0; k < kRightCopies; ++k) {
    buf.right_cost[k] = scratch.best.ptr<uint16_t>(5 + 2 * k) + b.dp;
    buf.right_d[k] = scratch.best.ptr<uint16_t>(6 + 2 * k) + b.dp;
  }
  return buf;
}

// Copy 0 of the right winners becomes the lexicographic (cost, d) minimum over the copies, for
// the right pixels 0 .. W - 1.
void merge_right_winners(const BandBuffers& buf, int width) {
  for (int x = 0; x < width; x += 32) {
    const __mmask32 in = width - x >= 32 ? ~__mmask32{0} : (__mmask32{1} << (width - x)) - 1;
    __m512i c = _mm512_maskz_loadu_epi16(in, buf.right_cost[0] + x);
    __m512i d = _mm512_maskz_loadu_epi16(in, buf.right_d[0] + x);
    for (int k = 1; k < kRightCopies; ++k) {
      const __m512i ck = _mm512_maskz_loadu_epi16(in, buf.right_cost[k] + x);
      const __m512i dk = _mm512_maskz_loadu_epi16(in, buf.right_d[k] + x);
      const __mmask32 take = _mm512_cmplt_epu16_mask(ck, c) |
                             (_mm512_cmpeq_epu16_mask(ck, c) & _mm512_cmplt_epu16_mask(dk, d));
      c = _mm512_mask_mov_epi16(c, take, ck);
      d = _mm512_mask_mov_epi16(d, take, dk);
    }
    _mm512_mask_storeu_epi16(buf.right_d[0] + x, in, d);
  }
}

void pad_right(const cv::Mat& right, int y, const BandShape& b, uint8_t* dst) {
  std::memcpy(dst + b.dp, right.ptr<uint8_t>(y), static_cast<size_t>(b.width));
}

// Per chunk c the disparities Dp - 1 - j of its lanes j.
struct LaneConstants {
  __m512i d[kMaxChunks];
  __m512i d_next[kMaxChunks];  // d + 1
  explicit LaneConstants(const BandShape& b) {
    alignas(64) uint16_t lane_d[32];
    for (int c = 0; c < b.chunks; ++c) {
      for (int k = 0; k < 32; ++k) lane_d[k] = static_cast<uint16_t>(b.dp - 1 - (32 * c + k));
      d[c] = _mm512_load_si512(lane_d);
      d_next[c] = _mm512_add_epi16(d[c], _mm512_set1_epi16(1));
    }
  }
};

struct LaneSums {
  __m512i acc[kMaxChunks];
  __m512i fresh[kMaxChunks];
};

template <int P, bool kNarrow>
void first_window_column_sums(const cv::Mat& left, const cv::Mat& right, int y_begin,
                              const BandShape& b, const BandBuffers& buf, SadScratch& scratch) {
  __m512i fresh[kMaxChunks];
  std::memset(scratch.colsum.data, 0, scratch.colsum.total() * sizeof(uint16_t));
  uint16_t* const colsum = scratch.colsum.ptr<uint16_t>(0);
  const size_t step = scratch.colsum.step1();
  for (int y = y_begin - b.r; y < y_begin + b.r; ++y) {
    pad_right(right, y, b, buf.right_in);
    const Rows rows{left.ptr<uint8_t>(y), buf.right_in, buf.zeros, buf.zeros};
    for (int x = 0; x < b.width; ++x)
      slide_column<P, kNarrow>(rows, x, b.chunks, colsum + step * static_cast<size_t>(x), fresh);
  }
}

Rows window_rows(const cv::Mat& left, const cv::Mat& right, int y, bool first, const BandShape& b,
                 const BandBuffers& buf) {
  pad_right(right, y + b.r, b, buf.right_in);
  if (!first) pad_right(right, y - b.r - 1, b, buf.right_out);
  return {left.ptr<uint8_t>(y + b.r), buf.right_in,
          first ? buf.zeros : left.ptr<uint8_t>(y - b.r - 1), first ? buf.zeros : buf.right_out};
}

// The lanes j < first_valid of chunk c (outside the search: d >= D, or x - d - r < 0).
__attribute__((always_inline)) inline __mmask32 outside_lanes(int first_valid, int c) {
  const int n = std::clamp(first_valid - 32 * c, 0, 32);
  return n == 32 ? ~__mmask32{0} : (__mmask32{1} << n) - 1;
}

template <int P, bool kNarrow, bool kLr, bool kSecond>
void sweep_row(const Rows& window, const BandShape& b, const LaneConstants& lanes,
               const BandBuffers& buffers, SadScratch& scratch) {
  // Local copies: the vector stores may alias anything, so fields read through a reference would
  // be reloaded at every pixel.
  const Rows rows = window;
  const BandBuffers buf = buffers;
  const int chunks = P > 0 ? P : b.chunks;
  const int dp = 32 * chunks;
  const int r = b.r, x_end = b.width - r, num_d = b.num_d;
  uint16_t* const colsum = scratch.colsum.ptr<uint16_t>(0);
  const size_t step = scratch.colsum.step1();
  const __m512i all_ones = _mm512_set1_epi16(-1);
  // The lanes' costs with a sentinel 0xFFFF on either side (lane -1 and lane dp), so that the
  // winner's neighbours are read without a branch.
  alignas(64) uint16_t lane_cost_buffer[kMaxChunks * 32 + 64];
  uint16_t* const lane_cost = lane_cost_buffer + 32;
  lane_cost[-1] = 0xFFFF;
  lane_cost[dp] = 0xFFFF;
  LaneSums s;
  __m512i cost_a[kMaxChunks], cost_b[kMaxChunks];
  for (int c = 0; c < chunks; ++c) s.acc[c] = _mm512_setzero_si512();
  for (int x = 0; x <= 2 * r; ++x) {
    slide_column<P, kNarrow>(rows, x, chunks, colsum + step * static_cast<size_t>(x), s.fresh);
    for (int c = 0; c < chunks; ++c) s.acc[c] = _mm512_add_epi16(s.acc[c], s.fresh[c]);
  }
  static_assert((kRightCopies & (kRightCopies - 1)) == 0);
  const auto pixel = [&](int x, auto masked, __m512i* cost) __attribute__((always_inline)) {
    if (!decltype(masked)::value || x > r) {
      // acc(x) = acc(x - 1) + colsum[x + r] - colsum[x - r - 1], colsum[x + r] slid first.
      slide_column<P, kNarrow>(rows, x + r, chunks, colsum + step * static_cast<size_t>(x + r),
                               s.fresh);
      const uint16_t* old = colsum + step * static_cast<size_t>(x - r - 1);
      for (int c = 0; c < chunks; ++c)
        s.acc[c] = _mm512_sub_epi16(_mm512_add_epi16(s.acc[c], s.fresh[c]),
                                    _mm512_loadu_si512(old + 32 * c));
    }
    const int first_valid = std::max(dp - num_d, dp - 1 - (x - r));
    if (decltype(masked)::value && first_valid > 0) {
      for (int c = 0; c < chunks; ++c)
        cost[c] = _mm512_mask_mov_epi16(s.acc[c], outside_lanes(first_valid, c), all_ones);
    } else {
      for (int c = 0; c < chunks; ++c) cost[c] = s.acc[c];
    }
    // The left winner: the minimal cost, and the smallest d (the largest lane) that has it;
    // without branches (the chunk holding it changes from pixel to pixel).
    __m512i m = cost[0];
    for (int c = 1; c < chunks; ++c) m = _mm512_min_epu16(m, cost[c]);
    const uint16_t min_cost = horizontal_min(m);
    const __m512i mv = _mm512_set1_epi16(static_cast<int16_t>(min_cost));
    int lane = 0;
    for (int c = 0; c < chunks; c += 2) {
      const uint64_t lo = _mm512_cmpeq_epu16_mask(cost[c], mv);
      const uint64_t hi = c + 1 < chunks ? _mm512_cmpeq_epu16_mask(cost[c + 1], mv) : 0u;
      const uint64_t mask = (hi << 32) | lo;
      const int found = 32 * c + 63 - __builtin_clzll(mask | 1);
      // An arithmetic select: GCC compiled `mask != 0 ? found : lane` into a branch.
      const int take = -static_cast<int>(mask != 0);
      lane ^= (lane ^ found) & take;
    }
    buf.best_d[x] = static_cast<uint16_t>(dp - 1 - lane);
    buf.best_cost[x] = min_cost;
    for (int c = 0; c < chunks; ++c) _mm512_store_si512(lane_cost + 32 * c, cost[c]);
    buf.cost_minus[x] = lane_cost[lane + 1];  // d - 1 (0xFFFF beyond the last lane)
    buf.cost_plus[x] = lane_cost[lane - 1];   // d + 1 (0xFFFF before lane 0)
    if constexpr (kSecond) {
      if constexpr (P == 1 || P == 2) {
        // Up to 64 lanes: the lanes next to the winner as a mask register, from a shift (no
        // table load on the path from the winner to its rival).
        // Bits lane - 1 .. lane + 1 (lane 0: bits 0, 1; lane 63: bits 62, 63), without a branch.
        // (The second term keeps bit lane + 1 where lane + 2 would leave the word.)
        const uint64_t near = ((uint64_t{0x7} << lane) >> 1) | (uint64_t{0x3} << lane);
        __m512i m2 = _mm512_mask_mov_epi16(cost[0], static_cast<__mmask32>(near), all_ones);
        if constexpr (P == 2)
          m2 = _mm512_min_epu16(
              m2, _mm512_mask_mov_epi16(cost[1], static_cast<__mmask32>(near >> 32), all_ones));
        buf.second[x] = horizontal_min(m2);
      } else {
        buf.second[x] = second_best(cost, chunks, lane);
      }
    }
  };
  // Right winners: lane j is a candidate of right pixel x - dp + 1 + j. Pixels come in pairs
  // (update_right_winners_pair); pair (or lone pixel) n updates copy n % kRightCopies.
  int update = 0;
  const auto single = [&](int x, auto masked) __attribute__((always_inline)) {
    pixel(x, masked, cost_a);
    if constexpr (kLr) {
      const int k = update++ & (kRightCopies - 1);
      update_right_winners(cost_a, chunks, lanes.d, buf.right_cost[k] + x - dp + 1,
                           buf.right_d[k] + x - dp + 1);
    }
  };
  const auto pair = [&](int x, auto masked, auto next_masked) __attribute__((always_inline)) {
    pixel(x, masked, cost_a);
    pixel(x + 1, next_masked, cost_b);
    if constexpr (kLr) {
      const int k = update++ & (kRightCopies - 1);
      update_right_winners_pair(cost_a, cost_b, chunks, lanes.d, lanes.d_next,
                                buf.right_cost[k] + x - dp + 1, buf.right_d[k] + x - dp + 1);
    }
  };
  // From x_full on no lane is outside the search: every lane is a searched disparity (D = Dp)
  // and no window leaves the right image (x - r >= Dp - 1); x_full > r.
  const int x_full = num_d == dp ? std::min(r + dp - 1, x_end) : x_end;
  for_each_column_pair(r, x_full, x_end, pair, single);
}

// finish_row (sad_kernel.h) for 16 pixels at a time: the same checks and the same float
// operations (finish_pixels; no fused multiply-add), so the same values.
void finish_row_vector(const BandBuffers& buf, const uint8_t* keep, const SadParams& p, int width,
                       const SadOutput& o, int y) {
  const float inf = std::numeric_limits<float>::infinity();
  const int r = p.radius, x_end = width - r;
  float* out =
      start_row_outputs({buf.best_d, buf.best_cost, buf.second, buf.right_d[0]}, p, width, o, y);
  const bool lr = p.lr_tolerance >= 0, unique = p.uniqueness > 0;
  const __m512 v_inf = _mm512_set1_ps(inf);
  const __m512 tolerance = _mm512_set1_ps(p.lr_tolerance);
  const __m512 unique_factor = _mm512_set1_ps(1.0f + p.uniqueness);
  const __m512 two = _mm512_set1_ps(2.0f), half = _mm512_set1_ps(0.5f);
  const __m512 minus_half = _mm512_set1_ps(-0.5f);
  const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m512i top_d = _mm512_set1_epi32(p.max_disparity - 1);
  const __m512i low16 = _mm512_set1_epi32(0xFFFF);
  const auto widen = [](__mmask16 in, const uint16_t* v) {
    return _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(in, v));
  };
  for (int x = r; x < x_end; x += 16) {
    const __mmask16 in =
        x_end - x >= 16 ? __mmask16{0xFFFF} : static_cast<__mmask16>((1u << (x_end - x)) - 1);
    const __m512i d = widen(in, buf.best_d + x);
    const __m512i xs = _mm512_add_epi32(_mm512_set1_epi32(x), lane);
    const __m512 d_f = _mm512_cvtepi32_ps(d);
    const __m512 c0 = _mm512_cvtepi32_ps(widen(in, buf.best_cost + x));
    __mmask16 ok = in;
    if (keep != nullptr)
      ok &= _mm_test_epi8_mask(_mm_maskz_loadu_epi8(in, keep + x),
                               _mm_maskz_loadu_epi8(in, keep + x));
    if (lr) {
      // right_d[x - d], x - d >= r: 32-bit gathers of the 16-bit array, low halves kept.
      const __m512i rd =
          _mm512_and_si512(_mm512_mask_i32gather_epi32(_mm512_setzero_si512(), in,
                                                       _mm512_sub_epi32(xs, d), buf.right_d[0], 2),
                           low16);
      const __m512 gap = _mm512_abs_ps(_mm512_sub_ps(_mm512_cvtepi32_ps(rd), d_f));
      ok &= _mm512_cmp_ps_mask(gap, tolerance, _CMP_LE_OQ);
    }
    if (unique) {
      const __m512 c2 = _mm512_cvtepi32_ps(widen(in, buf.second + x));
      ok &= _mm512_cmp_ps_mask(c2, _mm512_mul_ps(unique_factor, c0), _CMP_GE_OQ);
    }
    __m512 value = d_f;
    if (p.subpixel) {
      const __m512i d_max = _mm512_min_epi32(top_d, _mm512_sub_epi32(xs, _mm512_set1_epi32(r)));
      const __mmask16 inside =
          _mm512_cmpgt_epi32_mask(d, _mm512_setzero_si512()) & _mm512_cmplt_epi32_mask(d, d_max);
      const __m512 cm = _mm512_cvtepi32_ps(widen(in, buf.cost_minus + x));
      const __m512 cp = _mm512_cvtepi32_ps(widen(in, buf.cost_plus + x));
      const __m512 denom = _mm512_sub_ps(_mm512_max_ps(cm, cp), c0);
      const __mmask16 fit = inside & _mm512_cmp_ps_mask(denom, _mm512_setzero_ps(), _CMP_GT_OQ);
      // Lanes without a fit may divide by 0 or a negative number; their result is not used.
      const __m512 step = _mm512_div_ps(_mm512_sub_ps(cm, cp), _mm512_mul_ps(two, denom));
      const __m512 clamped = _mm512_min_ps(_mm512_max_ps(step, minus_half), half);
      value = _mm512_mask_add_ps(value, fit, value, clamped);
    }
    _mm512_mask_storeu_ps(out + x, in, _mm512_mask_blend_ps(ok, v_inf, value));
  }
}

template <int P, bool kNarrow, bool kLr, bool kSecond>
void band_rows(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
               const SadParams& prm, int y_begin, int y_end, SadScratch& scratch,
               const SadOutput& output) {
  const BandShape b = band_shape<P>(left.cols, prm);
  const BandBuffers buf = band_buffers(b, scratch);
  const LaneConstants lanes(b);
  first_window_column_sums<P, kNarrow>(left, right, y_begin, b, buf, scratch);
  for (int y = y_begin; y < y_end; ++y) {
    const Rows rows = window_rows(left, right, y, y == y_begin, b, buf);
    if constexpr (kLr) {
      for (int k = 0; k < kRightCopies; ++k) {
        std::fill(buf.right_cost[k] - b.dp, buf.right_cost[k] + b.width, uint16_t{0xFFFF});
        std::fill(buf.right_d[k] - b.dp, buf.right_d[k] + b.width, uint16_t{0});
      }
    }
    sweep_row<P, kNarrow, kLr, kSecond>(rows, b, lanes, buf, scratch);
    if constexpr (kLr) merge_right_winners(buf, b.width);
    finish_row_vector(buf, interest.empty() ? nullptr : interest.ptr<uint8_t>(y), prm, b.width,
                      output, y);
  }
}

template <int P>
void band(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest, const SadParams& prm,
          int y_begin, int y_end, SadScratch& scratch, const SadOutput& output) {
  with_band_options(left, right, prm, y_begin, y_end, [&](auto narrow, auto lr, auto second) {
    band_rows<P, decltype(narrow)::value, decltype(lr)::value, decltype(second)::value>(
        left, right, interest, prm, y_begin, y_end, scratch, output);
  });
}

}  // namespace

void sad_band_avx512(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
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
