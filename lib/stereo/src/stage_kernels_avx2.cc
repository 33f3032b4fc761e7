// The AVX2 variants of stage_kernels.h: the same results as the plain loops of stage_kernels.cc,
// 16 or 32 pixels a step; the columns the vector steps do not cover go through the same scalar
// expressions as the plain loops.
#include <immintrin.h>

#include <algorithm>
#include <limits>

#include "stage_kernels.h"

namespace headloc::detail {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

int window_sum(const uint16_t* v, int x, int radius) {
  int s = 0;
  for (int i = -radius; i <= radius; ++i) s += v[x + i];
  return s;
}

uint8_t interest_pixel(const uint16_t* const v[4], int w, int radius, bool edge_row, int keep_above,
                       int x) {
  const bool edge_column = x == 0 || x == w - 1;
  int s = 65535;
  if (edge_row) {
    if (!edge_column) s = window_sum(v[3], x, radius);
  } else if (edge_column) {
    s = window_sum(v[1], x, radius);
  } else {
    s = std::min(std::min(window_sum(v[0], x, radius), window_sum(v[1], x, radius)),
                 std::min(window_sum(v[2], x, radius), window_sum(v[3], x, radius)));
  }
  return s > keep_above ? 255 : 0;
}

// Sums below 2^16 (the window sums are), so the wrapping 16-bit adds are exact. kRadius > 0: that
// radius, unrolled (the SAD block of 9 and its neighbours); 0: `radius` at run time.
template <int kRadius>
inline __m256i window16(const uint16_t* v, int x, int radius) {
  const int r = kRadius > 0 ? kRadius : radius;
  const uint16_t* p = v + x - r;
  __m256i s = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
  for (int i = 1; i <= 2 * r; ++i)
    s = _mm256_add_epi16(s, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + i)));
  return s;
}

// Mask bytes of the interior columns x .. x + 15.
template <int kRadius>
inline void interest_chunk(const uint16_t* const v[4], int radius, bool edge_row, __m256i keep,
                           int x, uint8_t* mask) {
  __m256i m = window16<kRadius>(v[3], x, radius);
  if (!edge_row)
    m = _mm256_min_epu16(
        _mm256_min_epu16(window16<kRadius>(v[0], x, radius), window16<kRadius>(v[1], x, radius)),
        _mm256_min_epu16(window16<kRadius>(v[2], x, radius), m));
  // m > keep (unsigned) <=> the saturating m - keep is not 0; 0xFFFF lanes where kept.
  const __m256i rejected = _mm256_cmpeq_epi16(_mm256_subs_epu16(m, keep), _mm256_setzero_si256());
  const __m256i kept = _mm256_andnot_si256(rejected, _mm256_set1_epi16(-1));
  _mm_storeu_si128(
      reinterpret_cast<__m128i*>(mask + x),
      _mm_packs_epi16(_mm256_castsi256_si128(kept), _mm256_extracti128_si256(kept, 1)));
}

template <int kRadius>
void interest_row_avx2(const uint16_t* const v[4], int w, int radius, bool edge_row, int keep_above,
                       uint8_t* mask) {
  const __m256i keep = _mm256_set1_epi16(static_cast<short>(keep_above));
  int x = 1;
  for (; x + 16 <= w - 1; x += 16) interest_chunk<kRadius>(v, radius, edge_row, keep, x, mask);
  // The last interior columns as one more step ending at w - 2 (it recomputes some columns, with
  // the same values), where the row holds a step.
  if (x < w - 1 && w >= 18) {
    interest_chunk<kRadius>(v, radius, edge_row, keep, w - 17, mask);
    x = w - 1;
  }
  for (; x < w; ++x) mask[x] = interest_pixel(v, w, radius, edge_row, keep_above, x);
  if (w > 0) mask[0] = interest_pixel(v, w, radius, edge_row, keep_above, 0);
}

void interest_row_any_avx2(const uint16_t* const v[4], int w, int radius, bool edge_row,
                           int keep_above, uint8_t* mask) {
  switch (radius) {
    case 3:
      return interest_row_avx2<3>(v, w, radius, edge_row, keep_above, mask);
    case 4:
      return interest_row_avx2<4>(v, w, radius, edge_row, keep_above, mask);
    case 5:
      return interest_row_avx2<5>(v, w, radius, edge_row, keep_above, mask);
    default:
      return interest_row_avx2<0>(v, w, radius, edge_row, keep_above, mask);
  }
}

void difference_slide_avx2(const uint8_t* a, const uint8_t* c, int x0, int x1, int w,
                           const uint8_t* leave, uint8_t* enter, uint16_t* sum) {
  const auto scalar = [&](int x, int d) {
    enter[x] = static_cast<uint8_t>(d);
    sum[x] = static_cast<uint16_t>(sum[x] + d - leave[x]);
  };
  for (int x = 0; x < std::min(x0, w); ++x) scalar(x, 0);
  int x = x0;
  const auto add_words = [&](int at, __m128i entering, __m128i leaving) {
    __m256i* p = reinterpret_cast<__m256i*>(sum + at);
    _mm256_storeu_si256(
        p, _mm256_sub_epi16(_mm256_add_epi16(_mm256_loadu_si256(p), _mm256_cvtepu8_epi16(entering)),
                            _mm256_cvtepu8_epi16(leaving)));
  };
  for (; x + 32 <= x1; x += 32) {
    const __m256i u = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + x));
    const __m256i v = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(c + x));
    const __m256i d = _mm256_sub_epi8(_mm256_max_epu8(u, v), _mm256_min_epu8(u, v));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(enter + x), d);
    const __m256i out = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(leave + x));
    add_words(x, _mm256_castsi256_si128(d), _mm256_castsi256_si128(out));
    add_words(x + 16, _mm256_extracti128_si256(d, 1), _mm256_extracti128_si256(out, 1));
  }
  for (; x + 16 <= x1; x += 16) {
    const __m128i u = _mm_loadu_si128(reinterpret_cast<const __m128i*>(a + x));
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(c + x));
    const __m128i d = _mm_sub_epi8(_mm_max_epu8(u, v), _mm_min_epu8(u, v));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(enter + x), d);
    const __m256i out =
        _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(leave + x)));
    __m256i* s = reinterpret_cast<__m256i*>(sum + x);
    _mm256_storeu_si256(
        s, _mm256_sub_epi16(_mm256_add_epi16(_mm256_loadu_si256(s), _mm256_cvtepu8_epi16(d)), out));
  }
  for (; x < x1; ++x) scalar(x, std::max(a[x], c[x]) - std::min(a[x], c[x]));
  for (x = std::max(x1, x0); x < w; ++x) scalar(x, 0);
}

uint8_t x_sobel_pixel(const uint8_t* up, const uint8_t* mid, const uint8_t* down, int w, int cap,
                      int shift, int x) {
  const int xm = std::max(x - 1, 0), xp = std::min(x + 1, w - 1);
  const int s = (up[xp] - up[xm]) + 2 * (mid[xp] - mid[xm]) + (down[xp] - down[xm]);
  return static_cast<uint8_t>(std::clamp(s >> shift, -cap, cap) + cap);
}

// |s| <= 4 * 255 fits 16 bits; the arithmetic shift is C++20's >> on a negative int.
void x_sobel_row_avx2(const uint8_t* up, const uint8_t* mid, const uint8_t* down, int w, int cap,
                      int shift, uint8_t* out) {
  const __m256i hi = _mm256_set1_epi16(static_cast<short>(cap));
  const __m256i lo = _mm256_set1_epi16(static_cast<short>(-cap));
  const __m128i count = _mm_cvtsi32_si128(shift);
  const auto widen = [](const uint8_t* p) {
    return _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
  };
  const auto diff = [&](const uint8_t* row, int x) {
    return _mm256_sub_epi16(widen(row + x + 1), widen(row + x - 1));
  };
  int x = 1;
  for (; x + 16 <= w - 1; x += 16) {
    const __m256i s = _mm256_add_epi16(_mm256_add_epi16(diff(up, x), diff(down, x)),
                                       _mm256_slli_epi16(diff(mid, x), 1));
    const __m256i c = _mm256_add_epi16(
        _mm256_min_epi16(_mm256_max_epi16(_mm256_sra_epi16(s, count), lo), hi), hi);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + x),
                     _mm_packus_epi16(_mm256_castsi256_si128(c), _mm256_extracti128_si256(c, 1)));
  }
  for (; x < w; ++x) out[x] = x_sobel_pixel(up, mid, down, w, cap, shift, x);
  if (w > 0) out[0] = x_sobel_pixel(up, mid, down, w, cap, shift, 0);
}

// 0xFFFFFFFF lanes where p[i] != +inf (true for NaN too, as the plain !=).
inline __m256i measured8(const float* p) {
  return _mm256_castps_si256(_mm256_cmp_ps(_mm256_loadu_ps(p), _mm256_set1_ps(kInf), _CMP_NEQ_UQ));
}

// Bytes of 16 lanes of 32 bits (0 or all ones) in order.
inline __m128i bytes16(__m256i first8, __m256i next8) {
  const __m256i words = _mm256_permute4x64_epi64(_mm256_packs_epi32(first8, next8), 0xD8);
  return _mm_packs_epi16(_mm256_castsi256_si128(words), _mm256_extracti128_si256(words, 1));
}

int valid_row_avx2(const float* disparity, int w, uint8_t* valid) {
  int n = 0, x = 0;
  for (; x + 16 <= w; x += 16) {
    const __m128i bytes = bytes16(measured8(disparity + x), measured8(disparity + x + 8));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(valid + x), bytes);
    n += __builtin_popcount(static_cast<unsigned>(_mm_movemask_epi8(bytes)));
  }
  // The last w % 16 columns by the plain loop.
  return n + generic_stage_kernels().valid_row(disparity + x, w - x, valid + x);
}

int confidence_row_avx2(const uint16_t* best, const uint16_t* second, const uint8_t* valid, int w,
                        float threshold, float* confidence, uint8_t* confident) {
  const __m256i zero = _mm256_setzero_si256(), none = _mm256_set1_epi32(0xFFFF);
  const __m256 one = _mm256_set1_ps(1.0f), limit = _mm256_set1_ps(threshold);
  // Pixels x .. x + 7: the confidence stored, the confident lanes returned.
  const auto eight = [&](int x) {
    const __m256i a32 =
        _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(best + x)));
    const __m256i b32 =
        _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(second + x)));
    const __m256i v32 =
        _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(valid + x)));
    const __m256i unmeasured = _mm256_cmpeq_epi32(v32, zero);
    const __m256i margin_kept = _mm256_andnot_si256(
        _mm256_or_si256(unmeasured, _mm256_cmpeq_epi32(b32, none)), _mm256_set1_epi32(-1));
    const __m256 a = _mm256_cvtepi32_ps(a32), b = _mm256_cvtepi32_ps(b32);
    const __m256 margin = _mm256_div_ps(_mm256_sub_ps(b, a), _mm256_add_ps(b, one));
    const __m256 c = _mm256_and_ps(margin, _mm256_castsi256_ps(margin_kept));
    _mm256_storeu_ps(confidence + x, c);
    return _mm256_andnot_si256(unmeasured,
                               _mm256_castps_si256(_mm256_cmp_ps(c, limit, _CMP_GE_OQ)));
  };
  int n = 0, x = 0;
  for (; x + 16 <= w; x += 16) {
    const __m256i first = eight(x);
    const __m128i bytes = bytes16(first, eight(x + 8));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(confident + x), bytes);
    n += __builtin_popcount(static_cast<unsigned>(_mm_movemask_epi8(bytes)));
  }
  // The last w % 16 columns by the plain loop (the same float operations).
  return n + generic_stage_kernels().confidence_row(best + x, second + x, valid + x, w - x,
                                                    threshold, confidence + x, confident + x);
}

int measured_count_avx2(const float* p, int w) {
  int n = 0, x = 0;
  for (; x + 8 <= w; x += 8)
    n += __builtin_popcount(
        static_cast<unsigned>(_mm256_movemask_ps(_mm256_castsi256_ps(measured8(p + x)))));
  return n + generic_stage_kernels().measured_count(p + x, w - x);
}

// speckle.cc's to_fixed_row, 8 pixels: the same operations as its SSE2 step.
inline __m256i fixed8(const float* p) {
  const __m256 dv = _mm256_loadu_ps(p);
  const __m256 v =
      _mm256_min_ps(_mm256_mul_ps(dv, _mm256_set1_ps(16.0f)), _mm256_set1_ps(32767.0f));
  const __m256i t = _mm256_cvttps_epi32(v);
  const __m256 up =
      _mm256_cmp_ps(_mm256_sub_ps(v, _mm256_cvtepi32_ps(t)), _mm256_set1_ps(0.5f), _CMP_GE_OQ);
  const __m256i q = _mm256_sub_epi32(t, _mm256_castps_si256(up));
  const __m256i bad = _mm256_castps_si256(_mm256_cmp_ps(dv, _mm256_set1_ps(kInf), _CMP_EQ_OQ));
  return _mm256_or_si256(_mm256_andnot_si256(bad, q),
                         _mm256_and_si256(bad, _mm256_set1_epi32(-16)));
}

// Lanes x - 1 .. x + 14 of the 16-bit vectors (previous: x - 16 .. x - 1, current: x .. x + 15).
inline __m256i shifted_by_one(__m256i previous, __m256i current) {
  return _mm256_alignr_epi8(current, _mm256_permute2x128_si256(previous, current, 0x21), 14);
}

// 0xFFFF where a and b differ by more than max_diff; exact for max_diff < 32767, since a
// saturated difference is beyond it as the true one is.
inline __m256i apart(__m256i a, __m256i b, __m256i max_diff) {
  return _mm256_or_si256(_mm256_cmpgt_epi16(_mm256_subs_epi16(a, b), max_diff),
                         _mm256_cmpgt_epi16(_mm256_subs_epi16(b, a), max_diff));
}

// 16 bits, one per 16-bit lane (0 or all ones), in lane order.
inline uint16_t bits_of_words(__m256i words) {
  return static_cast<uint16_t>(_mm_movemask_epi8(
      _mm_packs_epi16(_mm256_castsi256_si128(words), _mm256_extracti128_si256(words, 1))));
}

// All ones in the 16-bit lanes whose bit of `bits` is set.
inline __m256i words_of_bits(uint16_t bits) {
  const __m256i select =
      _mm256_setr_epi16(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192,
                        static_cast<short>(16384), static_cast<short>(-32768));
  return _mm256_cmpeq_epi16(_mm256_and_si256(_mm256_set1_epi16(static_cast<short>(bits)), select),
                            select);
}

void speckle_row_avx2(const float* d, const int16_t* fixed_above, const uint16_t* run_break_above,
                      int w, int max_diff, int16_t* fixed, uint16_t* valid, uint16_t* run_break,
                      uint16_t* join) {
  constexpr int16_t kInvalid = -16;
  const __m256i invalid = _mm256_set1_epi16(kInvalid), limit = _mm256_set1_epi16(max_diff);
  const __m256i zero = _mm256_setzero_si256();
  // Column -1: invalid and not linked, so x = 0 breaks and joins where it links.
  __m256i previous_fixed = invalid, previous_link = zero;
  int x = 0;
  for (; x + 16 <= w; x += 16) {
    const __m256i f =
        _mm256_permute4x64_epi64(_mm256_packs_epi32(fixed8(d + x), fixed8(d + x + 8)), 0xD8);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(fixed + x), f);
    const __m256i fa = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(fixed_above + x));
    const __m256i fp = shifted_by_one(previous_fixed, f);
    const __m256i bad = _mm256_cmpeq_epi16(f, invalid);
    const __m256i brk =
        _mm256_or_si256(_mm256_or_si256(bad, _mm256_cmpeq_epi16(fp, invalid)), apart(f, fp, limit));
    const __m256i unlinked =
        _mm256_or_si256(_mm256_or_si256(bad, _mm256_cmpeq_epi16(fa, invalid)), apart(f, fa, limit));
    const __m256i link = _mm256_andnot_si256(unlinked, _mm256_set1_epi16(-1));
    const __m256i link_before = shifted_by_one(previous_link, link);
    const __m256i new_pair =
        _mm256_or_si256(_mm256_or_si256(words_of_bits(run_break_above[x / 16]), brk),
                        _mm256_cmpeq_epi16(link_before, zero));
    valid[x / 16] = static_cast<uint16_t>(~bits_of_words(bad));
    run_break[x / 16] = bits_of_words(brk);
    join[x / 16] = bits_of_words(_mm256_and_si256(link, new_pair));
    previous_fixed = f;
    previous_link = link;
  }
  if (x == w) return;
  const auto linked = [&](int i) {
    const int a = fixed_above[i], b = fixed[i];
    const int diff = a > b ? a - b : b - a;
    return a != kInvalid && b != kInvalid && diff <= max_diff;
  };
  // The last, partial element; the bits of columns >= w set.
  const int first = x;
  uint16_t valid_bits = 0xFFFF, break_bits = 0xFFFF, join_bits = 0xFFFF;
  for (; x < w; ++x) {
    const float v = std::min(d[x] * 16.0f, 32767.0f);
    const int t = static_cast<int>(v);
    const int q = t + (v - static_cast<float>(t) >= 0.5f ? 1 : 0);
    fixed[x] = d[x] == kInf ? kInvalid : static_cast<int16_t>(q);
    const int b = fixed[x];
    bool brk = true;
    if (x > 0) {
      const int a = fixed[x - 1];
      const int diff = a > b ? a - b : b - a;
      brk = a == kInvalid || b == kInvalid || diff > max_diff;
    }
    const bool break_above = ((run_break_above[x / 16] >> (x % 16)) & 1) != 0;
    const bool new_pair = x == 0 || !linked(x - 1) || break_above || brk;
    const auto bit = static_cast<uint16_t>(1u << (x - first));
    if (b == kInvalid) valid_bits = static_cast<uint16_t>(valid_bits & ~bit);
    if (!brk) break_bits = static_cast<uint16_t>(break_bits & ~bit);
    if (!(linked(x) && new_pair)) join_bits = static_cast<uint16_t>(join_bits & ~bit);
  }
  valid[first / 16] = valid_bits;
  run_break[first / 16] = break_bits;
  join[first / 16] = join_bits;
}

}  // namespace

const StageKernels& avx2_stage_kernels() {
  static const StageKernels k{
      interest_row_any_avx2, difference_slide_avx2, x_sobel_row_avx2, valid_row_avx2,
      confidence_row_avx2,   measured_count_avx2,   speckle_row_avx2, "avx2"};
  return k;
}

}  // namespace headloc::detail
