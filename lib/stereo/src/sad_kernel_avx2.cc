// The SAD row kernel with AVX2 intrinsics (compiled with -mavx2; chosen at run time).
//
// Same contract and layout as sad_kernel_impl.h (which the generic build compiles from plain
// loops), but fused per disparity: for each d the column sums are slid one row, then one pass over
// x forms the window sums, stores them and updates both the left and the right winner-take-all
// while the row is in L1. Costs are uint16; for the signed compares of AVX2 they are biased by
// 0x8000, which maps unsigned order onto signed order. The last chunk of a row is processed as an
// overlapping chunk that ends at the row's end: min updates are idempotent, so this is exact.
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include "sad_kernel.h"

namespace headloc::detail {
namespace {

constexpr int kPad = 32;  // bytes of zeros after each padded image row

// cs[x] += |li[x] - ri[x - d]| - |lo[x] - ro[x - d]| for x in [d, width), in chunks of 32 that may
// run past width into the padded part of cs (never read).
inline void slide_colsum(const uint8_t* li, const uint8_t* ri, const uint8_t* lo, const uint8_t* ro,
                         int d, int width, uint16_t* cs) {
  for (int x = d; x < width; x += 32) {
    const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(li + x));
    const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ri + x - d));
    const __m256i e = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(lo + x));
    const __m256i f = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ro + x - d));
    const __m256i din = _mm256_or_si256(_mm256_subs_epu8(a, b), _mm256_subs_epu8(b, a));
    const __m256i dout = _mm256_or_si256(_mm256_subs_epu8(e, f), _mm256_subs_epu8(f, e));
    const __m256i in_lo = _mm256_cvtepu8_epi16(_mm256_castsi256_si128(din));
    const __m256i in_hi = _mm256_cvtepu8_epi16(_mm256_extracti128_si256(din, 1));
    const __m256i out_lo = _mm256_cvtepu8_epi16(_mm256_castsi256_si128(dout));
    const __m256i out_hi = _mm256_cvtepu8_epi16(_mm256_extracti128_si256(dout, 1));
    __m256i* c0 = reinterpret_cast<__m256i*>(cs + x);
    __m256i* c1 = reinterpret_cast<__m256i*>(cs + x + 16);
    _mm256_storeu_si256(c0,
                        _mm256_add_epi16(_mm256_loadu_si256(c0), _mm256_sub_epi16(in_lo, out_lo)));
    _mm256_storeu_si256(c1,
                        _mm256_add_epi16(_mm256_loadu_si256(c1), _mm256_sub_epi16(in_hi, out_hi)));
  }
}

template <int R>
inline __m256i box_sum(const uint16_t* cs, int x) {
  __m256i acc = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(cs + x - R));
  for (int k = -R + 1; k <= R; ++k)
    acc = _mm256_add_epi16(acc, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(cs + x + k)));
  return acc;
}

inline void wta_update(int16_t* best, uint16_t* best_d, int i, __m256i biased, __m256i dv) {
  __m256i* pb = reinterpret_cast<__m256i*>(best + i);
  __m256i* pd = reinterpret_cast<__m256i*>(best_d + i);
  const __m256i b = _mm256_loadu_si256(pb);
  const __m256i better = _mm256_cmpgt_epi16(b, biased);
  _mm256_storeu_si256(pb, _mm256_min_epi16(b, biased));
  _mm256_storeu_si256(pd, _mm256_blendv_epi8(_mm256_loadu_si256(pd), dv, better));
}

template <int R>
void band(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest, const SadParams& p,
          int y_begin, int y_end, SadScratch& scratch, cv::Mat& disparity) {
  const int width = left.cols;
  const int num_d = p.max_disparity;
  const bool lr = p.lr_tolerance >= 0;
  scratch.ensure(width + kPad, num_d);
  if (scratch.rows.cols != width + kPad) {
    scratch.rows.create(5, width + kPad, CV_8UC1);
    scratch.rows.setTo(0);
  }
  uint8_t* li = scratch.rows.ptr<uint8_t>(0);
  uint8_t* ri = scratch.rows.ptr<uint8_t>(1);
  uint8_t* lo = scratch.rows.ptr<uint8_t>(2);
  uint8_t* ro = scratch.rows.ptr<uint8_t>(3);
  const uint8_t* zero = scratch.rows.ptr<uint8_t>(4);
  const auto load_row = [width](const cv::Mat& image, int y, uint8_t* dst) {
    std::memcpy(dst, image.ptr<uint8_t>(y), static_cast<size_t>(width));
  };
  uint16_t* colsum = scratch.colsum.ptr<uint16_t>();
  const size_t cs_step = scratch.colsum.step1();
  uint16_t* cost = scratch.cost.ptr<uint16_t>();
  const size_t cost_step = scratch.cost.step1();
  int16_t* best = reinterpret_cast<int16_t*>(scratch.best.ptr<uint16_t>(0));
  uint16_t* best_d = scratch.best.ptr<uint16_t>(1);
  int16_t* right_best = reinterpret_cast<int16_t*>(scratch.best.ptr<uint16_t>(2));
  uint16_t* right_d = scratch.best.ptr<uint16_t>(3);
  uint16_t* second = scratch.best.ptr<uint16_t>(4);
  const float inf = std::numeric_limits<float>::infinity();
  const __m256i bias = _mm256_set1_epi16(static_cast<int16_t>(0x8000));
  const int x_end = width - R;

  scratch.colsum.setTo(0);
  for (int y = y_begin - R; y <= y_begin + R; ++y) {
    load_row(left, y, li);
    load_row(right, y, ri);
    for (int d = 0; d < num_d; ++d)
      slide_colsum(li, ri, zero, zero, d, width, colsum + static_cast<size_t>(d) * cs_step);
  }

  for (int y = y_begin; y < y_end; ++y) {
    if (y > y_begin) {
      load_row(left, y + R, li);
      load_row(right, y + R, ri);
      load_row(left, y - R - 1, lo);
      load_row(right, y - R - 1, ro);
    }
    std::fill(best, best + width, std::numeric_limits<int16_t>::max());
    std::fill(best_d, best_d + width, 0);
    std::fill(right_best, right_best + width, std::numeric_limits<int16_t>::max());
    std::fill(right_d, right_d + width, 0);
    for (int d = 0; d < num_d; ++d) {
      uint16_t* cs = colsum + static_cast<size_t>(d) * cs_step;
      if (y > y_begin) slide_colsum(li, ri, lo, ro, d, width, cs);
      uint16_t* cd = cost + static_cast<size_t>(d) * cost_step;
      const int x0 = d + R;
      const int n = x_end - x0;
      if (n <= 0) continue;
      const __m256i dv = _mm256_set1_epi16(static_cast<int16_t>(d));
      if (n >= 16) {
        for (int x = x0;; x += 16) {
          if (x > x_end - 16) x = x_end - 16;  // overlapping last chunk
          const __m256i c = box_sum<R>(cs, x);
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(cd + x), c);
          const __m256i biased = _mm256_xor_si256(c, bias);
          wta_update(best, best_d, x, biased, dv);
          if (lr) wta_update(right_best, right_d, x - d, biased, dv);
          if (x == x_end - 16) break;
        }
      } else {
        for (int x = x0; x < x_end; ++x) {
          uint16_t c = 0;
          for (int k = -R; k <= R; ++k) c = static_cast<uint16_t>(c + cs[x + k]);
          cd[x] = c;
          const auto biased = static_cast<int16_t>(c ^ 0x8000);
          if (biased < best[x]) best[x] = biased, best_d[x] = static_cast<uint16_t>(d);
          if (lr && biased < right_best[x - d])
            right_best[x - d] = biased, right_d[x - d] = static_cast<uint16_t>(d);
        }
      }
    }
    if (p.uniqueness > 0) {
      std::fill(second, second + width, std::numeric_limits<uint16_t>::max());
      for (int d = 0; d < num_d; ++d) {
        const uint16_t* c = cost + static_cast<size_t>(d) * cost_step;
        for (int x = d + R; x < x_end; ++x) {
          const int gap = static_cast<int>(best_d[x]) - d;
          if ((gap > 1 || gap < -1) && c[x] < second[x]) second[x] = c[x];
        }
      }
    }

    float* out = disparity.ptr<float>(y);
    const uint8_t* keep = interest.empty() ? nullptr : interest.ptr<uint8_t>(y);
    std::fill(out, out + R, inf);
    std::fill(out + x_end, out + width, inf);
    for (int x = R; x < x_end; ++x) {
      const int d = best_d[x];
      bool ok = keep == nullptr || keep[x] != 0;
      if (ok && lr)
        ok = std::abs(static_cast<float>(right_d[x - d]) - static_cast<float>(d)) <= p.lr_tolerance;
      const auto best_cost = static_cast<uint16_t>(static_cast<uint16_t>(best[x]) ^ 0x8000);
      if (ok && p.uniqueness > 0)
        ok = static_cast<float>(second[x]) >= (1.0f + p.uniqueness) * static_cast<float>(best_cost);
      if (!ok) {
        out[x] = inf;
        continue;
      }
      float value = static_cast<float>(d);
      const int d_max = std::min(num_d - 1, x - R);
      if (p.subpixel && d > 0 && d < d_max) {
        const float c0 = best_cost;
        const float cm = cost[static_cast<size_t>(d - 1) * cost_step + x];
        const float cp = cost[static_cast<size_t>(d + 1) * cost_step + x];
        const float denom = cm - 2.0f * c0 + cp;
        if (denom > 0) value += std::clamp((cm - cp) / (2.0f * denom), -0.5f, 0.5f);
      }
      out[x] = value;
    }
  }
}

}  // namespace

void sad_band_avx2(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                   const SadParams& p, int y_begin, int y_end, SadScratch& scratch,
                   cv::Mat& disparity) {
  switch (p.radius) {
    case 1:
      return band<1>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 2:
      return band<2>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 3:
      return band<3>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 4:
      return band<4>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 5:
      return band<5>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 6:
      return band<6>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    case 7:
      return band<7>(left, right, interest, p, y_begin, y_end, scratch, disparity);
    default:
      CV_Assert(!"radius out of range");
  }
}

}  // namespace headloc::detail
