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
//    right pixel (two pixels per update), and the left one a minimum of 32-bit keys cost << 16 | d.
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
// The updated lanes are also written back to memory. kNarrow: every grey level of both images is
// at most 127 (the x-Sobel prefilter's 0..2 cap with cap <= 63; checked per band), so both
// differences are at most 127 and their difference fits a signed byte: one byte subtraction and
// one sign extension instead of two zero extensions and a 16-bit subtraction per half. Exact:
// the column sums are modular 16-bit sums either way.
template <int P, bool kNarrow>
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
    __m256i delta_lo, delta_hi;
    if constexpr (kNarrow) {
      // Grey levels <= 127: the differences fit signed bytes, |a - b| = abs(a - b).
      const __m256i din = _mm256_abs_epi8(_mm256_sub_epi8(a, b));
      const __m256i dout = _mm256_abs_epi8(_mm256_sub_epi8(e, f));
      const __m256i delta = _mm256_sub_epi8(din, dout);
      delta_lo = _mm256_cvtepi8_epi16(_mm256_castsi256_si128(delta));
      delta_hi = _mm256_cvtepi8_epi16(_mm256_extracti128_si256(delta, 1));
    } else {
      const __m256i din = _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a));
      const __m256i dout = _mm256_or_si256(_mm256_subs_epu8(e, f), _mm256_subs_epu8(f, e));
      delta_lo = _mm256_sub_epi16(_mm256_cvtepu8_epi16(_mm256_castsi256_si128(din)),
                                  _mm256_cvtepu8_epi16(_mm256_castsi256_si128(dout)));
      delta_hi = _mm256_sub_epi16(_mm256_cvtepu8_epi16(_mm256_extracti128_si256(din, 1)),
                                  _mm256_cvtepu8_epi16(_mm256_extracti128_si256(dout, 1)));
    }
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
  // Opaque to the compiler: otherwise it recomputed (centre + 16c - lane) for every chunk's load
  // instead of one base register with constant offsets.
  __asm__("" : "+r"(near_mask));
  const auto outside = [&](int c) {
    return _mm256_or_si256(
        cost[c], _mm256_loadu_si256(reinterpret_cast<const __m256i*>(near_mask + 16 * c)));
  };
  __m256i s;
  if (chunks == 4) {  // a tree: depth 2
    s = _mm256_min_epu16(_mm256_min_epu16(outside(0), outside(1)),
                         _mm256_min_epu16(outside(2), outside(3)));
  } else {
    s = outside(0);
    for (int c = 1; c < chunks; ++c) s = _mm256_min_epu16(s, outside(c));
  }
  const __m128i s8 = _mm_min_epu16(_mm256_castsi256_si128(s), _mm256_extracti128_si256(s, 1));
  return static_cast<uint16_t>(_mm_cvtsi128_si32(_mm_minpos_epu16(s8)));
}

// Right winners: lane j is a candidate of right pixel rc/rd[j]; candidates arrive in increasing
// d, so a strict compare keeps the smallest d among equal costs: the old winner stays where the
// unsigned minimum equals it (no bias for a signed compare needed).
// lane_d[c]: the disparities Dp - 1 - j of the lanes of chunk c (hoisted out of the pixel loop).
// Tried: the running minima in registers, shifted down one lane per pixel instead of reloaded
// from memory (no store-to-load forwarding across pixels): 5% more instructions and no faster
// (CPU time 0.69-0.72x StereoBM against 0.68-0.72x in the same runs).
__attribute__((always_inline)) inline void update_right_winners(const __m256i* cost, int chunks,
                                                                const __m256i* lane_d, uint16_t* rc,
                                                                uint16_t* rd) {
  for (int c = 0; c < chunks; ++c) {
    __m256i* pc = reinterpret_cast<__m256i*>(rc + 16 * c);
    __m256i* pd = reinterpret_cast<__m256i*>(rd + 16 * c);
    const __m256i old_cost = _mm256_loadu_si256(pc);
    const __m256i lower = _mm256_min_epu16(old_cost, cost[c]);
    const __m256i keep = _mm256_cmpeq_epi16(lower, old_cost);
    _mm256_storeu_si256(pc, lower);
    _mm256_storeu_si256(pd, _mm256_blendv_epi8(lane_d[c], _mm256_loadu_si256(pd), keep));
  }
}

// The right winners of two neighbouring pixels x (costs a) and x + 1 (costs b) in one update of
// memory. Lane j of a and lane j - 1 of b are candidates of the same right pixel x - Dp + 1 + j,
// at d = Dp - 1 - j and d + 1: b is moved up one lane (lane 0 gets 0xFFFF, no candidate) and
// merged with a in registers, a winning ties (the smaller d), then the merged candidates update
// rc/rd as update_right_winners does (the old winner, of a smaller d still, winning ties). The
// candidate left over, b's last lane (d = 0), is the first of right pixel x + 1: rc/rd[Dp].
// Half the loads and stores of two single updates, which bounded the sweep.
// lane_d_next[c]: lane_d[c] + 1.
__attribute__((always_inline)) inline void update_right_winners_pair(const __m256i* a,
                                                                     const __m256i* b, int chunks,
                                                                     const __m256i* lane_d,
                                                                     const __m256i* lane_d_next,
                                                                     uint16_t* rc, uint16_t* rd) {
  __m256i prev = _mm256_set1_epi16(-1);
  for (int c = 0; c < chunks; ++c) {
    const __m256i cur = b[c];
    // Lanes 16c - 1 .. 16c + 14 of b: the last lane of chunk c - 1, then lanes 0 .. 14 of c.
    const __m256i moved = _mm256_alignr_epi8(cur, _mm256_permute2x128_si256(prev, cur, 0x21), 14);
    prev = cur;
    const __m256i merged = _mm256_min_epu16(a[c], moved);
    const __m256i from_a = _mm256_cmpeq_epi16(merged, a[c]);
    const __m256i merged_d = _mm256_blendv_epi8(lane_d_next[c], lane_d[c], from_a);
    __m256i* pc = reinterpret_cast<__m256i*>(rc + 16 * c);
    __m256i* pd = reinterpret_cast<__m256i*>(rd + 16 * c);
    const __m256i old_cost = _mm256_loadu_si256(pc);
    const __m256i lower = _mm256_min_epu16(old_cost, merged);
    const __m256i keep = _mm256_cmpeq_epi16(lower, old_cost);
    _mm256_storeu_si256(pc, lower);
    _mm256_storeu_si256(pd, _mm256_blendv_epi8(merged_d, _mm256_loadu_si256(pd), keep));
  }
  const int dp = 16 * chunks;
  rc[dp] = static_cast<uint16_t>(_mm256_extract_epi16(prev, 15));
  rd[dp] = 0;
}

// The sizes of one band's search: D disparities in `pairs` pairs of 16-bit lane chunks (Dp =
// 32 pairs lanes), the window radius r, and which of the optional outputs are wanted.
struct BandShape {
  int width, num_d, r, pairs, chunks, dp;
  bool lr;           // the left-right check needs the right winners
  bool want_second;  // uniqueness or the cost outputs need the second-best cost
};

template <int P>
BandShape band_shape(int width, const SadParams& prm) {
  const int pairs = P > 0 ? P : (prm.max_disparity + 31) / 32;
  return {.width = width,
          .num_d = prm.max_disparity,
          .r = prm.radius,
          .pairs = pairs,
          .chunks = 2 * pairs,
          .dp = 32 * pairs,
          .lr = prm.lr_tolerance >= 0,
          .want_second = prm.uniqueness > 0 || prm.costs};
}

// The right winners are kept in kRightCopies copies, the n-th update of a row (a pair of pixels,
// update_right_winners_pair, or a lone one) updating copy n % kRightCopies, and merged after the
// row's sweep. With one copy the loads of an update overlap the stores of the one before at an
// offset of a lane or two, which the processor cannot forward from its store queue: every update
// waited for the previous one's stores to reach the cache. Each copy keeps its smallest cost with
// the smallest d among equal costs, so the lexicographic (cost, d) minimum over the copies is the
// same winner the single sweep in increasing d gives. (4 copies, when each pixel updated on its
// own, ran no faster than 2 with pairs.)
constexpr int kRightCopies = 2;

// The row's costs, pixel-major (SadScratch::cost): pixel x's Dp lanes at base + x * stride +
// kCostPad, with kCostPad lanes of 0xFFFF before them (the sentinels on either side of every
// pixel's lanes, so that the winner's neighbours are read without a branch).
constexpr int kCostPad = 16;

// The band's buffers in SadScratch: colsum (W x Dp), the padded right rows (entering, leaving),
// a row of zeros, the per-pixel left winners with the costs beside them, and the right winners
// (indexed by the right pixel xr, from -Dp; copy 0 holds the merged winners).
struct BandBuffers {
  uint8_t* right_in;
  uint8_t* right_out;
  const uint8_t* zeros;
  uint16_t* best_d;
  uint16_t* best_cost;
  uint16_t* cost_minus;  // the winner's cost at d - 1
  uint16_t* cost_plus;   // and at d + 1
  uint16_t* second;
  uint16_t* right_cost[kRightCopies];
  uint16_t* right_d[kRightCopies];
};

BandBuffers band_buffers(const BandShape& b, SadScratch& scratch) {
  if (scratch.colsum.rows != b.width || scratch.colsum.cols != b.dp)
    scratch.colsum.create(b.width, b.dp, CV_16UC1);
  // The row's costs (sweep_row): W + 1 pixels of kCostPad sentinels and Dp lanes, the sentinels
  // 0xFFFF (the sweep writes only the lanes).
  const int cost_len = (b.width + 1) * (b.dp + kCostPad);
  if (scratch.cost.rows != 1 || scratch.cost.cols != cost_len) {
    scratch.cost.create(1, cost_len, CV_16UC1);
    scratch.cost.setTo(0xFFFF);
  }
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
// the right pixels 0 .. W - 1 (the ones the left-right check reads).
void merge_right_winners(const BandBuffers& buf, int width) {
  uint16_t* cost0 = buf.right_cost[0];
  uint16_t* d0 = buf.right_d[0];
  int x = 0;
  for (; x + 16 <= width; x += 16) {
    __m256i c = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(cost0 + x));
    __m256i d = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d0 + x));
    for (int k = 1; k < kRightCopies; ++k) {
      const __m256i ck =
          _mm256_loadu_si256(reinterpret_cast<const __m256i*>(buf.right_cost[k] + x));
      const __m256i dk = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(buf.right_d[k] + x));
      // Costs unsigned: ck < c where min(ck, c) = ck and ck != c; d < 1024, so the signed
      // compare orders it.
      const __m256i same = _mm256_cmpeq_epi16(c, ck);
      const __m256i at_most = _mm256_cmpeq_epi16(_mm256_min_epu16(c, ck), ck);
      const __m256i take = _mm256_or_si256(_mm256_andnot_si256(same, at_most),
                                           _mm256_and_si256(same, _mm256_cmpgt_epi16(d, dk)));
      c = _mm256_blendv_epi8(c, ck, take);
      d = _mm256_blendv_epi8(d, dk, take);
    }
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(d0 + x), d);
  }
  for (; x < width; ++x) {
    for (int k = 1; k < kRightCopies; ++k) {
      const uint16_t ck = buf.right_cost[k][x];
      const uint16_t dk = buf.right_d[k][x];
      if (ck < cost0[x] || (ck == cost0[x] && dk < d0[x])) {
        cost0[x] = ck;
        d0[x] = dk;
      }
    }
  }
}

// right_in[k + Dp] = right(y, k): the zeros before it are the lanes outside the right image.
void pad_right(const cv::Mat& right, int y, const BandShape& b, uint8_t* dst) {
  std::memcpy(dst + b.dp, right.ptr<uint8_t>(y), static_cast<size_t>(b.width));
}

// Per lane j: its index, and per chunk c the disparities Dp - 1 - j of its lanes.
struct LaneConstants {
  alignas(32) uint16_t index[kMaxPairs * 32];
  __m256i d[2 * kMaxPairs];
  __m256i d_next[2 * kMaxPairs];  // d + 1
  explicit LaneConstants(const BandShape& b) {
    for (int j = 0; j < b.dp; ++j) index[j] = static_cast<uint16_t>(j);
    for (int c = 0; c < b.chunks; ++c) {
      d[c] = _mm256_sub_epi16(_mm256_set1_epi16(static_cast<int16_t>(b.dp - 1)),
                              _mm256_load_si256(reinterpret_cast<const __m256i*>(index) + c));
      d_next[c] = _mm256_add_epi16(d[c], _mm256_set1_epi16(1));
    }
  }
};

// Every lane's sums along a row's sweep: acc, the window sums of x; fresh, the column sums just
// slid.
struct LaneSums {
  __m256i acc[2 * kMaxPairs];
  __m256i fresh[2 * kMaxPairs];
};

// The column sums of the band's first window: its first 2r rows (the last one is added by the
// first row's sweep).
template <int P, bool kNarrow>
void first_window_column_sums(const cv::Mat& left, const cv::Mat& right, int y_begin,
                              const BandShape& b, const BandBuffers& buf, SadScratch& scratch) {
  __m256i fresh[2 * kMaxPairs];
  std::memset(scratch.colsum.data, 0, scratch.colsum.total() * sizeof(uint16_t));
  for (int y = y_begin - b.r; y < y_begin + b.r; ++y) {
    pad_right(right, y, b, buf.right_in);
    const Rows rows{left.ptr<uint8_t>(y), buf.right_in, buf.zeros, buf.zeros};
    for (int x = 0; x < b.width; ++x)
      slide_column<P, kNarrow>(rows, x, b.pairs, scratch.colsum.ptr<uint16_t>(x), fresh);
  }
}

// The rows entering (y + r) and leaving (y - r - 1) the window of row y; none leaves on the
// band's first row, whose window the first 2r rows have started.
Rows window_rows(const cv::Mat& left, const cv::Mat& right, int y, bool first, const BandShape& b,
                 const BandBuffers& buf) {
  pad_right(right, y + b.r, b, buf.right_in);
  if (!first) pad_right(right, y - b.r - 1, b, buf.right_out);
  return {left.ptr<uint8_t>(y + b.r), buf.right_in,
          first ? buf.zeros : left.ptr<uint8_t>(y - b.r - 1), first ? buf.zeros : buf.right_out};
}

// acc = the window sums of x = r: columns 0 .. 2r slid by one row, then summed.
template <int P, bool kNarrow>
__attribute__((always_inline)) inline void start_window_sums(const Rows& rows, int r, int pairs,
                                                             uint16_t* colsum, size_t step,
                                                             LaneSums& s) {
  const int chunks = 2 * pairs;
  for (int c = 0; c < chunks; ++c) s.acc[c] = _mm256_setzero_si256();
  for (int x = 0; x <= 2 * r; ++x) {
    slide_column<P, kNarrow>(rows, x, pairs, colsum + step * static_cast<size_t>(x), s.fresh);
    for (int c = 0; c < chunks; ++c) s.acc[c] = _mm256_add_epi16(s.acc[c], s.fresh[c]);
  }
}

// acc(x) = acc(x - 1) + colsum[x + r] - colsum[x - r - 1], colsum[x + r] slid by one row first.
template <int P, bool kNarrow>
__attribute__((always_inline)) inline void advance_window_sums(const Rows& rows, int x, int r,
                                                               int pairs, uint16_t* colsum,
                                                               size_t step, LaneSums& s) {
  const int chunks = 2 * pairs;
  slide_column<P, kNarrow>(rows, x + r, pairs, colsum + step * static_cast<size_t>(x + r), s.fresh);
  const __m256i* old =
      reinterpret_cast<const __m256i*>(colsum + step * static_cast<size_t>(x - r - 1));
  for (int c = 0; c < chunks; ++c)
    s.acc[c] = _mm256_sub_epi16(_mm256_add_epi16(s.acc[c], s.fresh[c]), _mm256_load_si256(old + c));
}

// cost = acc with the lanes j < first_valid (outside the search: d >= D, or x - d - r < 0)
// forced to 0xFFFF.
__attribute__((always_inline)) inline void mask_outside_search(const __m256i* acc, int chunks,
                                                               int first_valid,
                                                               const uint16_t* lane_index,
                                                               __m256i* cost) {
  if (first_valid > 0) {
    const __m256i limit = _mm256_set1_epi16(static_cast<int16_t>(first_valid));
    for (int c = 0; c < chunks; ++c) {
      const __m256i j = _mm256_load_si256(reinterpret_cast<const __m256i*>(lane_index) + c);
      cost[c] = _mm256_or_si256(acc[c], _mm256_cmpgt_epi16(limit, j));
    }
  } else {
    for (int c = 0; c < chunks; ++c) cost[c] = acc[c];
  }
}

struct LeftWinner {
  int lane;
  uint16_t cost;
};

// The left winner-take-all: the minimal cost, and the smallest d (the largest lane) that has it.
// First per lane position across the chunks, in 16 bits: a tree of minima, each carrying the d of
// its winner (the higher chunk's, of smaller d, on a tie); then across the 16 positions as the
// minimum of 32-bit keys cost << 16 | d, which orders by cost and then by d, so that the winner's
// cost and d come out of one reduction. (lane_d[c]: the d of chunk c's lanes.) Tried before it:
// the 16-bit minimum broadcast back to the lanes, a compare of each chunk with it and the highest
// set bit of the packed masks (35 operations a pixel for 4 chunks, 14 of them scalar); keys of
// every lane (8 unpacks, 22 operations, 11 of them shuffles).
__attribute__((always_inline)) inline LeftWinner left_winner(const __m256i* cost, int chunks,
                                                             const __m256i* lane_d) {
  __m256i m[kMaxPairs], dd[kMaxPairs];
  // Pairs of chunks (2c, 2c + 1); a last odd chunk as it is.
  int n = 0;
  for (int c = 0; c + 1 < chunks; c += 2, ++n) {
    m[n] = _mm256_min_epu16(cost[c], cost[c + 1]);
    dd[n] = _mm256_blendv_epi8(lane_d[c], lane_d[c + 1], _mm256_cmpeq_epi16(cost[c + 1], m[n]));
  }
  if (chunks & 1) {
    m[n] = cost[chunks - 1];
    dd[n] = lane_d[chunks - 1];
    ++n;
  }
  for (; n > 1; n = (n + 1) / 2) {
    int k = 0;
    for (int i = 0; i + 1 < n; i += 2, ++k) {
      const __m256i low = m[i];
      m[k] = _mm256_min_epu16(low, m[i + 1]);
      dd[k] = _mm256_blendv_epi8(dd[i], dd[i + 1], _mm256_cmpeq_epi16(m[i + 1], m[k]));
    }
    if (n & 1) {
      m[k] = m[n - 1];
      dd[k] = dd[n - 1];
    }
  }
  __m256i k =
      _mm256_min_epu32(_mm256_unpacklo_epi16(dd[0], m[0]), _mm256_unpackhi_epi16(dd[0], m[0]));
  k = _mm256_min_epu32(k, _mm256_permute2x128_si256(k, k, 0x01));
  k = _mm256_min_epu32(k, _mm256_shuffle_epi32(k, _MM_SHUFFLE(1, 0, 3, 2)));
  k = _mm256_min_epu32(k, _mm256_shuffle_epi32(k, _MM_SHUFFLE(2, 3, 0, 1)));
  const auto key = static_cast<uint32_t>(_mm256_cvtsi256_si32(k));
  return {16 * chunks - 1 - static_cast<int>(key & 0xFFFF), static_cast<uint16_t>(key >> 16)};
}

// One row of the band in two passes over x. The sweep: the window sums slid along x, written
// to the row's cost buffer (lanes outside the search 0xFFFF), and the right winners (kLr), whose
// running minima chain one pixel to the next (updated a pair of pixels at a time). Then the
// winners, pixel by pixel independent of each other: the left winner with its neighbours' costs
// (sub-pixel) and the second-best cost (kSecond). In one pass the long chain from a pixel's sums
// through its winner to its rival (about 70 cycles) kept little more than one pixel's vector work
// in flight; split, the winners of consecutive pixels overlap. The options are template arguments,
// not tests at every pixel.
template <int P, bool kNarrow, bool kLr, bool kSecond>
void sweep_row(const Rows& window, const BandShape& b, const LaneConstants& lanes,
               const BandBuffers& buffers, SadScratch& scratch) {
  // Local copies: the vector stores may alias anything (__m256i is may_alias), so fields read
  // through a reference would be reloaded at every pixel.
  const Rows rows = window;
  const BandBuffers buf = buffers;
  const int pairs = P > 0 ? P : b.pairs;
  const int chunks = 2 * pairs;
  const int dp = 32 * pairs;
  const int r = b.r, x_end = b.width - r, num_d = b.num_d;
  const size_t cost_stride = static_cast<size_t>(dp) + kCostPad;
  uint16_t* const cost_row = scratch.cost.ptr<uint16_t>(0) + kCostPad;
  LaneSums s;
  __m256i cost[2 * kMaxPairs] = {};
  __m256i next_cost[2 * kMaxPairs] = {};
  // Hoisted for the same reason.
  uint16_t* const colsum = scratch.colsum.ptr<uint16_t>(0);
  const size_t step = scratch.colsum.step1();
  start_window_sums<P, kNarrow>(rows, r, pairs, colsum, step, s);
  static_assert((kRightCopies & (kRightCopies - 1)) == 0);
  // The costs of pixel x into c, and to the row's cost buffer.
  const auto pixel_costs = [&](int x, auto masked, __m256i* c_out) __attribute__((always_inline)) {
    if constexpr (decltype(masked)::value) {
      if (x > r) advance_window_sums<P, kNarrow>(rows, x, r, pairs, colsum, step, s);
      mask_outside_search(s.acc, chunks, std::max(dp - num_d, dp - 1 - (x - r)), lanes.index,
                          c_out);
    } else {
      advance_window_sums<P, kNarrow>(rows, x, r, pairs, colsum, step, s);
      for (int c = 0; c < chunks; ++c) c_out[c] = s.acc[c];
    }
    __m256i* out = reinterpret_cast<__m256i*>(cost_row + cost_stride * static_cast<size_t>(x));
    for (int c = 0; c < chunks; ++c) _mm256_store_si256(out + c, c_out[c]);
  };
  // Right winners: lane j is a candidate of right pixel x - dp + 1 + j. Pixels come in pairs
  // (update_right_winners_pair); pair (or lone pixel) n updates copy n % kRightCopies.
  int update = 0;
  const auto single = [&](int x, auto masked) __attribute__((always_inline)) {
    pixel_costs(x, masked, cost);
    if constexpr (kLr) {
      const int k = update++ & (kRightCopies - 1);
      update_right_winners(cost, chunks, lanes.d, buf.right_cost[k] + x - dp + 1,
                           buf.right_d[k] + x - dp + 1);
    }
  };
  const auto pair = [&](int x, auto masked, auto next_masked) __attribute__((always_inline)) {
    pixel_costs(x, masked, cost);
    pixel_costs(x + 1, next_masked, next_cost);
    if constexpr (kLr) {
      const int k = update++ & (kRightCopies - 1);
      update_right_winners_pair(cost, next_cost, chunks, lanes.d, lanes.d_next,
                                buf.right_cost[k] + x - dp + 1, buf.right_d[k] + x - dp + 1);
    }
  };
  // From x_full on no lane is outside the search: every lane is a searched disparity (D = Dp)
  // and no window leaves the right image (x - r >= Dp - 1); x_full > r.
  const int x_full = num_d == dp ? std::min(r + dp - 1, x_end) : x_end;
  for_each_column_pair(r, x_full, x_end, pair, single);

  for (int x = r; x < x_end; ++x) {
    const uint16_t* lane_cost = cost_row + cost_stride * static_cast<size_t>(x);
    for (int c = 0; c < chunks; ++c)
      cost[c] = _mm256_load_si256(reinterpret_cast<const __m256i*>(lane_cost) + c);
    const LeftWinner w = left_winner(cost, chunks, lanes.d);
    buf.best_d[x] = static_cast<uint16_t>(dp - 1 - w.lane);
    buf.best_cost[x] = w.cost;
    // Lane -1 is the sentinel before the pixel's lanes, lane dp the one before the next pixel's.
    buf.cost_minus[x] = lane_cost[w.lane + 1];  // d - 1
    buf.cost_plus[x] = lane_cost[w.lane - 1];   // d + 1
    if constexpr (kSecond) buf.second[x] = second_best(cost, chunks, w.lane);
  }
}

// finish_row (sad_kernel.h) for 8 pixels at a time, the rest by finish_pixels: the same checks
// and the same float operations (no fused multiply-add: the file is not compiled with -mfma), so
// the same values.
void finish_row_vector(const BandBuffers& buf, const uint8_t* keep, const SadParams& p, int width,
                       const SadOutput& o, int y) {
  const RowWinners winners{buf.best_d, buf.best_cost, buf.second, buf.right_d[0]};
  const int r = p.radius, x_end = width - r;
  float* out = start_row_outputs(winners, p, width, o, y);
  const bool lr = p.lr_tolerance >= 0, unique = p.uniqueness > 0;
  const __m256 v_inf = _mm256_set1_ps(std::numeric_limits<float>::infinity());
  const __m256 tolerance = _mm256_set1_ps(p.lr_tolerance);
  const __m256 unique_factor = _mm256_set1_ps(1.0f + p.uniqueness);
  const __m256 two = _mm256_set1_ps(2.0f), half = _mm256_set1_ps(0.5f);
  const __m256 minus_half = _mm256_set1_ps(-0.5f);
  const __m256 sign = _mm256_set1_ps(-0.0f);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i top_d = _mm256_set1_epi32(p.max_disparity - 1);
  const __m256i low16 = _mm256_set1_epi32(0xFFFF);
  const auto widen = [](const uint16_t* v) {
    return _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(v)));
  };
  int x = r;
  for (; x + 8 <= x_end; x += 8) {
    const __m256i d = widen(buf.best_d + x);
    const __m256i xs = _mm256_add_epi32(_mm256_set1_epi32(x), lane);
    const __m256 d_f = _mm256_cvtepi32_ps(d);
    const __m256 c0 = _mm256_cvtepi32_ps(widen(buf.best_cost + x));
    __m256 ok = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
    if (keep != nullptr) {
      const __m256i k =
          _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(keep + x)));
      ok = _mm256_castsi256_ps(
          _mm256_xor_si256(_mm256_cmpeq_epi32(k, _mm256_setzero_si256()), _mm256_set1_epi32(-1)));
    }
    if (lr) {
      // right_d[x - d], x - d >= r: 32-bit gathers of the 16-bit array, low halves kept.
      const __m256i rd =
          _mm256_and_si256(_mm256_i32gather_epi32(reinterpret_cast<const int*>(buf.right_d[0]),
                                                  _mm256_sub_epi32(xs, d), 2),
                           low16);
      const __m256 gap = _mm256_andnot_ps(sign, _mm256_sub_ps(_mm256_cvtepi32_ps(rd), d_f));
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(gap, tolerance, _CMP_LE_OQ));
    }
    if (unique) {
      const __m256 c2 = _mm256_cvtepi32_ps(widen(buf.second + x));
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(c2, _mm256_mul_ps(unique_factor, c0), _CMP_GE_OQ));
    }
    __m256 value = d_f;
    if (p.subpixel) {
      const __m256i d_max = _mm256_min_epi32(top_d, _mm256_sub_epi32(xs, _mm256_set1_epi32(r)));
      const __m256i inside = _mm256_and_si256(_mm256_cmpgt_epi32(d, _mm256_setzero_si256()),
                                              _mm256_cmpgt_epi32(d_max, d));
      const __m256 cm = _mm256_cvtepi32_ps(widen(buf.cost_minus + x));
      const __m256 cp = _mm256_cvtepi32_ps(widen(buf.cost_plus + x));
      const __m256 denom = _mm256_sub_ps(_mm256_max_ps(cm, cp), c0);
      const __m256 fit = _mm256_and_ps(_mm256_castsi256_ps(inside),
                                       _mm256_cmp_ps(denom, _mm256_setzero_ps(), _CMP_GT_OQ));
      // Lanes without a fit may divide by 0 or a negative number; their result is not used.
      const __m256 step = _mm256_div_ps(_mm256_sub_ps(cm, cp), _mm256_mul_ps(two, denom));
      const __m256 clamped = _mm256_min_ps(_mm256_max_ps(step, minus_half), half);
      value = _mm256_blendv_ps(value, _mm256_add_ps(value, clamped), fit);
    }
    _mm256_storeu_ps(out + x, _mm256_blendv_ps(v_inf, value, ok));
  }
  const auto neighbours = [cost_minus = buf.cost_minus, cost_plus = buf.cost_plus](int i, int) {
    return std::pair<float, float>(cost_minus[i], cost_plus[i]);
  };
  finish_pixels(winners, keep, p, neighbours, out, x, x_end);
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
        std::fill(buf.right_d[k] - b.dp, buf.right_d[k] + b.width, 0);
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
