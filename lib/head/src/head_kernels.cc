#include "headloc/head/head_kernels.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace headloc {
namespace {

constexpr float kInfF = std::numeric_limits<float>::infinity();

void require_measured_inputs(const cv::Mat& disparity, const cv::Mat& valid) {
  CV_Assert(disparity.type() == CV_32FC1);
  CV_Assert(valid.empty() || (valid.type() == CV_8UC1 && valid.size() == disparity.size()));
}

// One point of measure_level's grid, as head_stages.cc computed it before this file: cv::Vec3d's
// arithmetic (dot and norm sum from 0 in index order), `&` of the four bounds.
bool level_point(const float* d, int u, int v, const LevelRowTest& t) {
  if (d == nullptr || u < t.u_first || u >= t.cols) return false;
  const float dv = d[u];
  if (!(std::isfinite(dv) && dv > 0.0f)) return false;
  const double z = t.fb / static_cast<double>(dv);
  const cv::Vec3d q = cv::Vec3d((u - t.cx) * z / t.f, (v - t.cy) * z / t.f, z) - t.c3;
  const double rise = q.dot(t.up);
  const double r = cv::norm(q - rise * t.up);
  return static_cast<bool>(static_cast<int>(r >= 0.17) & static_cast<int>(r <= 0.32) &
                           static_cast<int>(rise > -0.10) & static_cast<int>(rise < 0.06));
}

}  // namespace

void measured_disparity_reference(const cv::Mat& disparity, const cv::Mat& valid, cv::Mat& out) {
  require_measured_inputs(disparity, valid);
  out = disparity.clone();
  if (!valid.empty()) out.setTo(static_cast<double>(kInfF), valid == 0);
}

void measured_disparity(const cv::Mat& disparity, const cv::Mat& valid, cv::Mat& out) {
  require_measured_inputs(disparity, valid);
  // A fresh buffer when out shares the disparity's (the caller's copy must not be overwritten).
  if (out.data == disparity.data) out.release();
  out.create(disparity.size(), CV_32FC1);
  if (valid.empty()) {
    disparity.copyTo(out);
    return;
  }
  const int cols = disparity.cols;
  for (int y = 0; y < disparity.rows; ++y) {
    const float* __restrict d = disparity.ptr<float>(y);
    const std::uint8_t* __restrict m = valid.ptr<std::uint8_t>(y);
    float* __restrict o = out.ptr<float>(y);
    int x = 0;
#if defined(__SSE2__)
    const __m128i zero = _mm_setzero_si128();
    const __m128 inf = _mm_set1_ps(kInfF);
    for (; x + 16 <= cols; x += 16) {
      const __m128i bad8 = _mm_cmpeq_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(m + x)),
                                          zero);  // 0xff: not valid
      const __m128i lo16 = _mm_unpacklo_epi8(bad8, bad8), hi16 = _mm_unpackhi_epi8(bad8, bad8);
      const __m128i bad32[4] = {_mm_unpacklo_epi16(lo16, lo16), _mm_unpackhi_epi16(lo16, lo16),
                                _mm_unpacklo_epi16(hi16, hi16), _mm_unpackhi_epi16(hi16, hi16)};
      for (int k = 0; k < 4; ++k) {
        const __m128 bad = _mm_castsi128_ps(bad32[k]);
        const __m128 v = _mm_loadu_ps(d + x + 4 * k);
        _mm_storeu_ps(o + x + 4 * k, _mm_or_ps(_mm_and_ps(bad, inf), _mm_andnot_ps(bad, v)));
      }
    }
#endif
    for (; x < cols; ++x) o[x] = m[x] != 0 ? d[x] : kInfF;
  }
}

long long count_level_points_reference(const float* d, int v, int u0, int u1, int step,
                                       const LevelRowTest& t) {
  long long level = 0;
  for (int u = u0; u <= u1; u += step) level += level_point(d, u, v, t) ? 1 : 0;
  return level;
}

namespace detail {

long long count_level_points_sse2(const float* d, int v, int u0, int u1, int step,
                                  const LevelRowTest& t) {
  if (d == nullptr) return 0;
  long long level = 0;
  int u = u0;
#if defined(__SSE2__)
  // Two points a vector, every operation of level_point in its order (the sums from 0 as
  // cv::Vec3d's dot and norm do them); the lanes without a valid disparity are masked, not
  // branched on.
  const __m128d fb = _mm_set1_pd(t.fb), f = _mm_set1_pd(t.f), cx = _mm_set1_pd(t.cx);
  const __m128d c3x = _mm_set1_pd(t.c3[0]), c3y = _mm_set1_pd(t.c3[1]), c3z = _mm_set1_pd(t.c3[2]);
  const __m128d upx = _mm_set1_pd(t.up[0]), upy = _mm_set1_pd(t.up[1]), upz = _mm_set1_pd(t.up[2]);
  const __m128d vy = _mm_set1_pd(v - t.cy), zero = _mm_setzero_pd();
  const __m128d inf = _mm_set1_pd(std::numeric_limits<double>::infinity());
  const __m128d r_lo = _mm_set1_pd(0.17), r_hi = _mm_set1_pd(0.32);
  const __m128d rise_lo = _mm_set1_pd(-0.10), rise_hi = _mm_set1_pd(0.06);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto lane = [&](int uu) {
    return uu >= t.u_first && uu < t.cols ? static_cast<double>(d[uu]) : nan;
  };
  for (; u + step <= u1; u += 2 * step) {
    const __m128d dd = _mm_set_pd(lane(u + step), lane(u));
    const __m128d uu = _mm_set_pd(static_cast<double>(u + step), static_cast<double>(u));
    const __m128d valid = _mm_and_pd(_mm_cmpgt_pd(dd, zero), _mm_cmplt_pd(dd, inf));
    const __m128d z = _mm_div_pd(fb, dd);
    const __m128d qx = _mm_sub_pd(_mm_div_pd(_mm_mul_pd(_mm_sub_pd(uu, cx), z), f), c3x);
    const __m128d qy = _mm_sub_pd(_mm_div_pd(_mm_mul_pd(vy, z), f), c3y);
    const __m128d qz = _mm_sub_pd(z, c3z);
    const __m128d rise =
        _mm_add_pd(_mm_add_pd(_mm_add_pd(zero, _mm_mul_pd(qx, upx)), _mm_mul_pd(qy, upy)),
                   _mm_mul_pd(qz, upz));
    const __m128d wx = _mm_sub_pd(qx, _mm_mul_pd(upx, rise));
    const __m128d wy = _mm_sub_pd(qy, _mm_mul_pd(upy, rise));
    const __m128d wz = _mm_sub_pd(qz, _mm_mul_pd(upz, rise));
    const __m128d r = _mm_sqrt_pd(_mm_add_pd(
        _mm_add_pd(_mm_add_pd(zero, _mm_mul_pd(wx, wx)), _mm_mul_pd(wy, wy)), _mm_mul_pd(wz, wz)));
    const __m128d in =
        _mm_and_pd(_mm_and_pd(_mm_and_pd(valid, _mm_cmpge_pd(r, r_lo)), _mm_cmple_pd(r, r_hi)),
                   _mm_and_pd(_mm_cmpgt_pd(rise, rise_lo), _mm_cmplt_pd(rise, rise_hi)));
    const int lanes = _mm_movemask_pd(in);  // a 2-bit mask
    level += (lanes & 1) + (lanes >> 1);
  }
#endif
  for (; u <= u1; u += step) level += level_point(d, u, v, t) ? 1 : 0;
  return level;
}

#if defined(__x86_64__)
// The same with four points a vector (AVX; no FMA, so no contraction: the same roundings).
// Divisions and square roots are most of its time, and a 256-bit divide issues four at the
// rate the 128-bit one issues two on current x86 cores.
__attribute__((target("avx"))) long long count_level_points_avx(const float* d, int v, int u0,
                                                                int u1, int step,
                                                                const LevelRowTest& t) {
  if (d == nullptr) return 0;
  long long level = 0;
  int u = u0;
  const __m256d fb = _mm256_set1_pd(t.fb), f = _mm256_set1_pd(t.f), cx = _mm256_set1_pd(t.cx);
  const __m256d c3x = _mm256_set1_pd(t.c3[0]), c3y = _mm256_set1_pd(t.c3[1]),
                c3z = _mm256_set1_pd(t.c3[2]);
  const __m256d upx = _mm256_set1_pd(t.up[0]), upy = _mm256_set1_pd(t.up[1]),
                upz = _mm256_set1_pd(t.up[2]);
  const __m256d vy = _mm256_set1_pd(v - t.cy), zero = _mm256_setzero_pd();
  const __m256d inf = _mm256_set1_pd(std::numeric_limits<double>::infinity());
  const __m256d r_lo = _mm256_set1_pd(0.17), r_hi = _mm256_set1_pd(0.32);
  const __m256d rise_lo = _mm256_set1_pd(-0.10), rise_hi = _mm256_set1_pd(0.06);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto lane = [&](int uu) {
    return uu >= t.u_first && uu < t.cols ? static_cast<double>(d[uu]) : nan;
  };
  for (; u + 3 * step <= u1; u += 4 * step) {
    const __m256d dd =
        _mm256_set_pd(lane(u + 3 * step), lane(u + 2 * step), lane(u + step), lane(u));
    const __m256d uu =
        _mm256_set_pd(static_cast<double>(u + 3 * step), static_cast<double>(u + 2 * step),
                      static_cast<double>(u + step), static_cast<double>(u));
    const __m256d valid =
        _mm256_and_pd(_mm256_cmp_pd(dd, zero, _CMP_GT_OQ), _mm256_cmp_pd(dd, inf, _CMP_LT_OQ));
    const __m256d z = _mm256_div_pd(fb, dd);
    const __m256d qx =
        _mm256_sub_pd(_mm256_div_pd(_mm256_mul_pd(_mm256_sub_pd(uu, cx), z), f), c3x);
    const __m256d qy = _mm256_sub_pd(_mm256_div_pd(_mm256_mul_pd(vy, z), f), c3y);
    const __m256d qz = _mm256_sub_pd(z, c3z);
    const __m256d rise = _mm256_add_pd(
        _mm256_add_pd(_mm256_add_pd(zero, _mm256_mul_pd(qx, upx)), _mm256_mul_pd(qy, upy)),
        _mm256_mul_pd(qz, upz));
    const __m256d wx = _mm256_sub_pd(qx, _mm256_mul_pd(upx, rise));
    const __m256d wy = _mm256_sub_pd(qy, _mm256_mul_pd(upy, rise));
    const __m256d wz = _mm256_sub_pd(qz, _mm256_mul_pd(upz, rise));
    const __m256d r = _mm256_sqrt_pd(_mm256_add_pd(
        _mm256_add_pd(_mm256_add_pd(zero, _mm256_mul_pd(wx, wx)), _mm256_mul_pd(wy, wy)),
        _mm256_mul_pd(wz, wz)));
    const __m256d in =
        _mm256_and_pd(_mm256_and_pd(_mm256_and_pd(valid, _mm256_cmp_pd(r, r_lo, _CMP_GE_OQ)),
                                    _mm256_cmp_pd(r, r_hi, _CMP_LE_OQ)),
                      _mm256_and_pd(_mm256_cmp_pd(rise, rise_lo, _CMP_GT_OQ),
                                    _mm256_cmp_pd(rise, rise_hi, _CMP_LT_OQ)));
    const int lanes = _mm256_movemask_pd(in);  // a 4-bit mask
    level += (lanes & 1) + ((lanes >> 1) & 1) + ((lanes >> 2) & 1) + (lanes >> 3);
  }
  for (; u <= u1; u += step) level += level_point(d, u, v, t) ? 1 : 0;
  return level;
}
#endif

bool level_points_use_avx() {
#if defined(__x86_64__)
  static const bool avx = __builtin_cpu_supports("avx");
  return avx;
#else
  return false;
#endif
}

}  // namespace detail

long long count_level_points(const float* d, int v, int u0, int u1, int step,
                             const LevelRowTest& t) {
#if defined(__x86_64__)
  if (detail::level_points_use_avx()) return detail::count_level_points_avx(d, v, u0, u1, step, t);
#endif
  return detail::count_level_points_sse2(d, v, u0, u1, step, t);
}

void select_positive_ranks_reference(const float* v, std::size_t n, const std::size_t* ranks,
                                     std::size_t count, float* out) {
  std::vector<float> copy(v, v + n);
  for (std::size_t i = 0; i < count; ++i) {
    const auto at = copy.begin() + static_cast<std::ptrdiff_t>(ranks[i]);
    std::nth_element(copy.begin(), at, copy.end());
    out[i] = *at;
  }
}

namespace {

std::uint32_t float_bits(float x) {
  std::uint32_t b = 0;
  std::memcpy(&b, &x, sizeof b);
  return b;
}

}  // namespace

void select_positive_ranks(const float* v, std::size_t n, float lo, float hi,
                           const std::size_t* ranks, std::size_t count, float* out,
                           std::vector<std::uint32_t>& scratch) {
  constexpr std::size_t kSmall = 64, kMaxRanks = 8;
  constexpr std::uint32_t kMaxBuckets = 1024;
  if (n < kSmall || count > kMaxRanks || !(lo >= 0.0f && lo < hi && std::isfinite(hi))) {
    select_positive_ranks_reference(v, n, ranks, count, out);
    return;
  }
  // Keys: the bits above lo's; every value in (lo, hi] has a key in [1, span].
  const std::uint32_t base = float_bits(lo), span = float_bits(hi) - base;
  int shift = 0;
  while ((span >> shift) >= kMaxBuckets) ++shift;
  const std::size_t buckets = (span >> shift) + 1;
  // Two histograms, the even and the odd values (neighbouring pixels often share a bucket: one
  // histogram's increments would wait on each other), then summed.
  scratch.assign(2 * buckets, 0);
  std::uint32_t* __restrict even = scratch.data();
  std::uint32_t* __restrict odd = even + buckets;
  std::size_t i = 0;
  for (; i + 2 <= n; i += 2) {
    ++even[(float_bits(v[i]) - base) >> shift];
    ++odd[(float_bits(v[i + 1]) - base) >> shift];
  }
  if (i < n) ++even[(float_bits(v[i]) - base) >> shift];
  for (std::size_t k = 0; k < buckets; ++k) even[k] += odd[k];
  const std::uint32_t* hist = even;
  // The bucket of each rank and its rank inside it, ranks taken in increasing order.
  std::size_t order[kMaxRanks], bucket[kMaxRanks], inner[kMaxRanks];
  for (std::size_t k = 0; k < count; ++k) order[k] = k;
  std::sort(order, order + count,
            [&](std::size_t a, std::size_t b) { return ranks[a] < ranks[b]; });
  std::size_t b = 0, below = 0;  // values in the buckets before b
  for (std::size_t k = 0; k < count; ++k) {
    const std::size_t r = ranks[order[k]];
    while (below + hist[b] <= r) below += hist[b++];
    bucket[order[k]] = b;
    inner[order[k]] = r - below;
  }
  // Each wanted bucket's values, gathered once (bucket q holds the values whose bits lie in
  // [base + q << shift, base + (q + 1) << shift): a range of floats, as bits and values order
  // alike), and the ranks inside it selected in increasing order (each over the part above the
  // previous).
  std::vector<float> values;
  for (std::size_t k = 0; k < count; ++k) {
    const std::size_t first = order[k];
    if (k > 0 && bucket[order[k - 1]] == bucket[first]) continue;  // gathered with the previous
    const std::uint32_t want = static_cast<std::uint32_t>(bucket[first]);
    const std::uint32_t from = base + (want << shift);
    const std::uint64_t to = static_cast<std::uint64_t>(base) +
                             (static_cast<std::uint64_t>(want + 1) << shift);  // exclusive
    values.resize(hist[want] + 1);  // one more: every value is written, the kept ones advance
    float* __restrict kept = values.data();
    std::size_t m = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const std::uint32_t bits = float_bits(v[j]);
      kept[m] = v[j];
      m += static_cast<std::size_t>(bits >= from) & static_cast<std::size_t>(bits < to);
    }
    values.resize(m);
    std::size_t start = 0;
    for (std::size_t q = k; q < count && bucket[order[q]] == want; ++q) {
      const std::size_t at = inner[order[q]];
      if (at >= start) {
        std::nth_element(values.begin() + static_cast<std::ptrdiff_t>(start),
                         values.begin() + static_cast<std::ptrdiff_t>(at), values.end());
        start = at + 1;
      }
      out[order[q]] = values[at];
    }
  }
}

float small_kth_smallest_reference(const float* values, int n, int k) {
  std::vector<float> copy(values, values + n);
  std::nth_element(copy.begin(), copy.begin() + k, copy.end());
  return copy[static_cast<std::size_t>(k)];
}

float small_kth_smallest(const float* values, int n, int k) {
#if defined(__SSE2__)
  // Four comparisons a step, the values padded with NaN (no comparison with it holds: the
  // padding is never counted); the same counts, so the same value.
  constexpr int kMax = 32;
  if (n <= kMax) {
    alignas(16) float v[kMax];
    const int padded = (n + 3) & ~3;
    for (int j = 0; j < padded; ++j) {
      v[j] = j < n ? values[j] : std::numeric_limits<float>::quiet_NaN();
    }
    float result = values[0];
    for (int i = 0; i < n; ++i) {
      const __m128 x = _mm_set1_ps(v[i]);
      __m128i below = _mm_setzero_si128(), at_or_below = _mm_setzero_si128();
      for (int j = 0; j < padded; j += 4) {
        const __m128 w = _mm_load_ps(v + j);
        below = _mm_sub_epi32(below, _mm_castps_si128(_mm_cmplt_ps(w, x)));
        at_or_below = _mm_sub_epi32(at_or_below, _mm_castps_si128(_mm_cmple_ps(w, x)));
      }
      alignas(16) int b[4], a[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(b), below);
      _mm_store_si128(reinterpret_cast<__m128i*>(a), at_or_below);
      const int nb = b[0] + b[1] + b[2] + b[3], na = a[0] + a[1] + a[2] + a[3];
      result = nb <= k && k < na ? v[i] : result;
    }
    return result;
  }
#endif
  float result = values[0];
  for (int i = 0; i < n; ++i) {
    const float x = values[i];
    int below = 0, at_or_below = 0;
    for (int j = 0; j < n; ++j) {
      below += static_cast<int>(values[j] < x);
      at_or_below += static_cast<int>(values[j] <= x);
    }
    result = below <= k && k < at_or_below ? x : result;
  }
  return result;
}

double next_up(double x) {
  if (std::isnan(x) || x == std::numeric_limits<double>::infinity()) return x;
  if (x == 0) return std::numeric_limits<double>::denorm_min();  // from +0 and -0
  std::uint64_t b = 0;
  std::memcpy(&b, &x, sizeof b);
  b = x > 0 ? b + 1 : b - 1;  // away from 0 above it, towards 0 below
  std::memcpy(&x, &b, sizeof x);
  return x;
}

namespace {

// std::floor(x) as an int (surface_fit.cc's floor_to_int): truncation, one less for a negative
// non-integer; outside +-2^30 and for NaN std::floor itself.
int floor_to_int(double x) {
  if (!(std::abs(x) < 1073741824.0)) return static_cast<int>(std::floor(x));
  const int t = static_cast<int>(x);
  return static_cast<double>(t) > x ? t - 1 : t;
}

// One pixel of surface_residuals; false when its match leaves the crop.
inline bool residual_of(const SurfaceResidualInput& in, int i, double* r, double* value,
                        double* dx) {
  const double* theta = in.theta;
  const cv::Vec4d& phi = in.phi[i];
  double d = 0;
  for (int a = 0; a < 4; ++a) d += theta[a] * phi[a];
  const double xr = in.px[i].x - d - in.origin.x;
  const int yr = in.px[i].y - in.origin.y;
  const int x0 = floor_to_int(xr);
  if (x0 < 0 || x0 + 1 >= in.right_grey->cols || yr < 0 || yr >= in.right_grey->rows) {
    return false;
  }
  const double a = xr - x0;
  const float* rrow = in.right_grey->ptr<float>(yr);
  const float* grow = in.right_dx->ptr<float>(yr);
  const double rv = (1 - a) * static_cast<double>(rrow[x0]) + a * static_cast<double>(rrow[x0 + 1]);
  const double gv = (1 - a) * static_cast<double>(grow[x0]) + a * static_cast<double>(grow[x0 + 1]);
  *r = in.left_value[i] - (theta[4] * rv + theta[5]);
  *value = rv;
  *dx = gv;
  return true;
}

}  // namespace

int surface_residuals_reference(const SurfaceResidualInput& in, const SurfaceResidualOutput& out) {
  int used = 0;
  for (int i = 0; i < in.n; ++i) {
    if (!residual_of(in, i, out.r + used, out.right_value + used, out.right_dx + used)) continue;
    out.index[used] = i;
    ++used;
  }
  return used;
}

namespace detail {

#if defined(__x86_64__)
__attribute__((target("avx2"))) int surface_residuals_avx2(const SurfaceResidualInput& in,
                                                           const SurfaceResidualOutput& out) {
  CV_Assert(in.right_grey->type() == CV_32FC1 && in.right_dx->type() == CV_32FC1 &&
            in.right_grey->size() == in.right_dx->size());
  const int cols = in.right_grey->cols, rows = in.right_grey->rows;
  const int grey_stride = static_cast<int>(in.right_grey->step1());
  const int dx_stride = static_cast<int>(in.right_dx->step1());
  const float* grey = in.right_grey->ptr<float>(0);
  const float* deriv = in.right_dx->ptr<float>(0);
  const double* t = in.theta;
  const __m256d t0 = _mm256_set1_pd(t[0]), t1 = _mm256_set1_pd(t[1]), t2 = _mm256_set1_pd(t[2]);
  const __m256d t3 = _mm256_set1_pd(t[3]), gain = _mm256_set1_pd(t[4]);
  const __m256d bias = _mm256_set1_pd(t[5]), zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1);
  const __m256d ox = _mm256_set1_pd(static_cast<double>(in.origin.x));
  const __m128i oy = _mm_set1_epi32(in.origin.y);
  const __m128i col_limit = _mm_set1_epi32(cols - 1), row_limit = _mm_set1_epi32(rows);
  const __m128i minus_one = _mm_set1_epi32(-1), one_i = _mm_set1_epi32(1);
  const __m128i vgrey_stride = _mm_set1_epi32(grey_stride), vdx_stride = _mm_set1_epi32(dx_stride);
  const __m256i split = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);  // x of 4 points, then y
  int used = 0, i = 0;
  for (; i + 4 <= in.n; i += 4) {
    // phi of the 4 pixels, transposed: p_a holds phi[a] of each.
    const __m256d q0 = _mm256_loadu_pd(&in.phi[i][0]), q1 = _mm256_loadu_pd(&in.phi[i + 1][0]);
    const __m256d q2 = _mm256_loadu_pd(&in.phi[i + 2][0]), q3 = _mm256_loadu_pd(&in.phi[i + 3][0]);
    const __m256d l01 = _mm256_unpacklo_pd(q0, q1), h01 = _mm256_unpackhi_pd(q0, q1);
    const __m256d l23 = _mm256_unpacklo_pd(q2, q3), h23 = _mm256_unpackhi_pd(q2, q3);
    const __m256d p0 = _mm256_permute2f128_pd(l01, l23, 0x20);
    const __m256d p1 = _mm256_permute2f128_pd(h01, h23, 0x20);
    const __m256d p2 = _mm256_permute2f128_pd(l01, l23, 0x31);
    const __m256d p3 = _mm256_permute2f128_pd(h01, h23, 0x31);
    // d = ((((0 + t0 p0) + t1 p1) + t2 p2) + t3 p3), as the reference's loop adds.
    __m256d d = _mm256_add_pd(zero, _mm256_mul_pd(t0, p0));
    d = _mm256_add_pd(d, _mm256_mul_pd(t1, p1));
    d = _mm256_add_pd(d, _mm256_mul_pd(t2, p2));
    d = _mm256_add_pd(d, _mm256_mul_pd(t3, p3));
    const __m256i xy = _mm256_permutevar8x32_epi32(
        _mm256_loadu_si256(reinterpret_cast<const __m256i*>(&in.px[i])), split);
    const __m128i px_x = _mm256_castsi256_si128(xy), px_y = _mm256_extracti128_si256(xy, 1);
    const __m256d xr = _mm256_sub_pd(_mm256_sub_pd(_mm256_cvtepi32_pd(px_x), d), ox);
    const __m128i yr = _mm_sub_epi32(px_y, oy);
    // floor, then the int: exact for |x| < 2^31; beyond it (and NaN) INT_MIN, as the reference's
    // conversion gives, which fails x0 >= 0.
    const __m128i x0 = _mm256_cvttpd_epi32(_mm256_floor_pd(xr));
    const __m128i ok = _mm_and_si128(
        _mm_and_si128(_mm_cmpgt_epi32(x0, minus_one),
                      _mm_cmpgt_epi32(col_limit, _mm_add_epi32(x0, one_i))),
        _mm_and_si128(_mm_cmpgt_epi32(yr, minus_one), _mm_cmpgt_epi32(row_limit, yr)));
    if (_mm_movemask_ps(_mm_castsi128_ps(ok)) != 0xf) {  // a pixel leaves the crop: one by one
      for (int k = i; k < i + 4; ++k) {
        if (!residual_of(in, k, out.r + used, out.right_value + used, out.right_dx + used)) {
          continue;
        }
        out.index[used] = k;
        ++used;
      }
      continue;
    }
    const __m256d a = _mm256_sub_pd(xr, _mm256_cvtepi32_pd(x0));
    const __m256d one_minus_a = _mm256_sub_pd(one, a);
    const __m128i gi = _mm_add_epi32(_mm_mullo_epi32(yr, vgrey_stride), x0);
    const __m128i di = _mm_add_epi32(_mm_mullo_epi32(yr, vdx_stride), x0);
    const __m256d r0 = _mm256_cvtps_pd(_mm_i32gather_ps(grey, gi, 4));
    const __m256d r1 = _mm256_cvtps_pd(_mm_i32gather_ps(grey + 1, gi, 4));
    const __m256d g0 = _mm256_cvtps_pd(_mm_i32gather_ps(deriv, di, 4));
    const __m256d g1 = _mm256_cvtps_pd(_mm_i32gather_ps(deriv + 1, di, 4));
    const __m256d rv = _mm256_add_pd(_mm256_mul_pd(one_minus_a, r0), _mm256_mul_pd(a, r1));
    const __m256d gv = _mm256_add_pd(_mm256_mul_pd(one_minus_a, g0), _mm256_mul_pd(a, g1));
    const __m256d left = _mm256_loadu_pd(in.left_value + i);
    const __m256d r = _mm256_sub_pd(left, _mm256_add_pd(_mm256_mul_pd(gain, rv), bias));
    _mm256_storeu_pd(out.r + used, r);
    _mm256_storeu_pd(out.right_value + used, rv);
    _mm256_storeu_pd(out.right_dx + used, gv);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out.index + used),
                     _mm_add_epi32(_mm_set1_epi32(i), _mm_setr_epi32(0, 1, 2, 3)));
    used += 4;
  }
  for (; i < in.n; ++i) {
    if (!residual_of(in, i, out.r + used, out.right_value + used, out.right_dx + used)) continue;
    out.index[used] = i;
    ++used;
  }
  return used;
}
#endif

bool surface_residuals_use_avx2() {
#if defined(__x86_64__)
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
#else
  return false;
#endif
}

}  // namespace detail

int surface_residuals(const SurfaceResidualInput& in, const SurfaceResidualOutput& out) {
#if defined(__x86_64__)
  if (detail::surface_residuals_use_avx2()) return detail::surface_residuals_avx2(in, out);
#endif
  return surface_residuals_reference(in, out);
}

void huber_normal_sums_reference(const cv::Vec4d* phi, const int* index, const double* r,
                                 const double* right_value, const double* right_dx, std::size_t n,
                                 double gain, double c, HuberNormalSums& out) {
  for (std::size_t j = 0; j < n; ++j) {
    const cv::Vec4d& f = phi[index[j]];
    const double rj = r[j];
    const double w = std::abs(rj) <= c ? 1.0 : c / std::abs(rj);
    // d(prediction)/d(theta): prediction = gain R(u - d) + bias.
    const double gd = -gain * right_dx[j];
    const double jrow[6] = {gd * f[0], gd * f[1], gd * f[2], gd * f[3], right_value[j], 1.0};
    for (int a = 0; a < 6; ++a) {
      const double wa = w * jrow[a];
      out.g[a] += wa * rj;
      for (int b = a; b < 6; ++b) out.h[a][b] += wa * jrow[b];
    }
    out.wsum += w;
    out.wss += w * rj * rj;
  }
}

void huber_normal_sums(const cv::Vec4d* phi, const int* index, const double* r,
                       const double* right_value, const double* right_dx, std::size_t n,
                       double gain, double c, HuberNormalSums& out) {
#if defined(__SSE2__)
  // The reference's sums, two entries of a row a vector ((a, b) and (a, b + 1) both add
  // w J_a J_{b, b+1}), each entry still summing its terms in increasing j. The reference lost
  // its time to a mispredicted branch on |r| <= c and to accumulators kept in memory (each add
  // waiting on the previous pixel's store): here the weights come first without a branch, and
  // three passes over the pixels keep every accumulator in a register.
  std::vector<double> weight(n);
  {
    const __m128d cv2 = _mm_set1_pd(c), one = _mm_set1_pd(1.0);
    const __m128d abs_mask = _mm_castsi128_pd(_mm_set1_epi64x(0x7fffffffffffffffLL));
    std::size_t j = 0;
    for (; j + 2 <= n; j += 2) {
      const __m128d a = _mm_and_pd(_mm_loadu_pd(r + j), abs_mask);
      const __m128d inside = _mm_cmple_pd(a, cv2);
      const __m128d q = _mm_div_pd(cv2, a);
      _mm_storeu_pd(weight.data() + j,
                    _mm_or_pd(_mm_and_pd(inside, one), _mm_andnot_pd(inside, q)));
    }
    for (; j < n; ++j) weight[j] = std::abs(r[j]) <= c ? 1.0 : c / std::abs(r[j]);
  }
  // J_j = (gd phi_0..3, R, 1), gd = -gain R_x, as the pairs (J0, J1), (J2, J3), (J4, J5); the
  // pairs (J1, J2) and (J3, J4) by shuffles (not loads from a stored row: those missed the
  // store forwarding).
  struct Jacobian {
    __m128d j01, j23, j45;
  };
  const auto jacobian = [&](std::size_t j) {
    const cv::Vec4d& f = phi[index[j]];
    const __m128d gd = _mm_set1_pd(-gain * right_dx[j]);
    return Jacobian{_mm_mul_pd(gd, _mm_loadu_pd(&f[0])), _mm_mul_pd(gd, _mm_loadu_pd(&f[2])),
                    _mm_set_pd(1.0, right_value[j])};
  };
  const auto acc = [](__m128d& s, __m128d wa, __m128d jb) {
    s = _mm_add_pd(s, _mm_mul_pd(wa, jb));
  };
  const auto lo = [](__m128d v) { return _mm_unpacklo_pd(v, v); };
  const auto hi = [](__m128d v) { return _mm_unpackhi_pd(v, v); };
  const auto mid = [](__m128d a, __m128d b) { return _mm_shuffle_pd(a, b, 1); };  // (a1, b0)
  const auto load = [](const double* p) { return _mm_loadu_pd(p); };
  {  // rows 0 and 1, sum w and sum w r^2
    __m128d h00 = load(&out.h[0][0]), h02 = load(&out.h[0][2]), h04 = load(&out.h[0][4]);
    __m128d h11 = load(&out.h[1][1]), h13 = load(&out.h[1][3]);
    double h15 = out.h[1][5];
    __m128d sums = _mm_set_pd(out.wss, out.wsum);
    for (std::size_t j = 0; j < n; ++j) {
      const Jacobian jr = jacobian(j);
      const double w = weight[j], rj = r[j];
      const __m128d wa01 = _mm_mul_pd(_mm_set1_pd(w), jr.j01);
      const __m128d wa0 = lo(wa01), wa1 = hi(wa01);
      acc(h00, wa0, jr.j01);
      acc(h02, wa0, jr.j23);
      acc(h04, wa0, jr.j45);
      acc(h11, wa1, mid(jr.j01, jr.j23));
      acc(h13, wa1, mid(jr.j23, jr.j45));
      h15 += _mm_cvtsd_f64(wa1) * 1.0;  // J5 = 1
      sums = _mm_add_pd(sums, _mm_set_pd(w * rj * rj, w));
    }
    _mm_storeu_pd(&out.h[0][0], h00);
    _mm_storeu_pd(&out.h[0][2], h02);
    _mm_storeu_pd(&out.h[0][4], h04);
    _mm_storeu_pd(&out.h[1][1], h11);
    _mm_storeu_pd(&out.h[1][3], h13);
    out.h[1][5] = h15;
    out.wsum = _mm_cvtsd_f64(sums);
    out.wss = _mm_cvtsd_f64(hi(sums));
  }
  {  // g and row 2
    __m128d g01 = load(out.g), g23 = load(out.g + 2), g45 = load(out.g + 4);
    __m128d h22 = load(&out.h[2][2]), h24 = load(&out.h[2][4]);
    for (std::size_t j = 0; j < n; ++j) {
      const Jacobian jr = jacobian(j);
      const __m128d wv = _mm_set1_pd(weight[j]), rv = _mm_set1_pd(r[j]);
      const __m128d wa01 = _mm_mul_pd(wv, jr.j01), wa23 = _mm_mul_pd(wv, jr.j23),
                    wa45 = _mm_mul_pd(wv, jr.j45);
      acc(g01, wa01, rv);
      acc(g23, wa23, rv);
      acc(g45, wa45, rv);
      const __m128d wa2 = lo(wa23);
      acc(h22, wa2, jr.j23);
      acc(h24, wa2, jr.j45);
    }
    _mm_storeu_pd(out.g, g01);
    _mm_storeu_pd(out.g + 2, g23);
    _mm_storeu_pd(out.g + 4, g45);
    _mm_storeu_pd(&out.h[2][2], h22);
    _mm_storeu_pd(&out.h[2][4], h24);
  }
  {  // rows 3 to 5
    __m128d h33 = load(&out.h[3][3]), h44 = load(&out.h[4][4]);
    double h35 = out.h[3][5], h55 = out.h[5][5];
    for (std::size_t j = 0; j < n; ++j) {
      const Jacobian jr = jacobian(j);
      const __m128d wv = _mm_set1_pd(weight[j]);
      const __m128d wa23 = _mm_mul_pd(wv, jr.j23), wa45 = _mm_mul_pd(wv, jr.j45);
      const __m128d wa3 = hi(wa23);
      acc(h33, wa3, mid(jr.j23, jr.j45));
      h35 += _mm_cvtsd_f64(wa3) * 1.0;
      acc(h44, lo(wa45), jr.j45);
      h55 += _mm_cvtsd_f64(hi(wa45)) * 1.0;
    }
    _mm_storeu_pd(&out.h[3][3], h33);
    out.h[3][5] = h35;
    _mm_storeu_pd(&out.h[4][4], h44);
    out.h[5][5] = h55;
  }
#else
  huber_normal_sums_reference(phi, index, r, right_value, right_dx, n, gain, c, out);
#endif
}

}  // namespace headloc
