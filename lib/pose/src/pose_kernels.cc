#include "headloc/pose/pose_kernels.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <vector>

#include <opencv2/imgproc.hpp>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define HEADLOC_POSE_AREA_AVX2 1
#endif

// HEADLOC_POSE_CLONES compiles a plain loop twice, for AVX2 and for the baseline x86-64, and the
// loader picks the clone this processor runs (as lib/stereo/src/simd_clones.h; not under
// ThreadSanitizer, whose runtime is not ready when the ifunc resolver runs). The file is compiled
// with -ffp-contract=off (lib/pose/CMakeLists.txt): no multiply-add may fuse, so every clone
// rounds as the references do.
#if defined(__SANITIZE_THREAD__)
#define HEADLOC_POSE_NO_IFUNC 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define HEADLOC_POSE_NO_IFUNC 1
#endif
#endif
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(HEADLOC_POSE_NO_IFUNC)
#define HEADLOC_POSE_CLONES __attribute__((target_clones("avx2", "default")))
// Also an AVX-512 clone (x86-64-v4) where it measured faster (the grey window's rows, the back
// projection); the others lost with it.
#define HEADLOC_POSE_CLONES_V4 __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#else
#define HEADLOC_POSE_CLONES
#define HEADLOC_POSE_CLONES_V4
#endif

namespace headloc {
namespace {

// cv::getRectSubPix's fixed point for 8-bit images: weights scaled by 2^16.
constexpr int kSubpixShift = 16;
// One row of getRectSubPix's inside case: n = width * channels values, cn the channel step.
HEADLOC_POSE_CLONES_V4
void subpix_row(const std::uint8_t* r0, const std::uint8_t* r1, int n, int cn, int a11, int a12,
                int a21, int a22, std::uint8_t* out) {
  for (int j = 0; j < n; ++j) {
    const int s = r0[j] * a11 + r0[j + cn] * a12 + r1[j] * a21 + r1[j + cn] * a22;
    out[j] = static_cast<std::uint8_t>((s + (1 << (kSubpixShift - 1))) >> kSubpixShift);
  }
}

// cv::saturate_cast<uchar>(float): round to nearest even, then clamp.
std::uint8_t round_to_u8(float v) { return cv::saturate_cast<std::uint8_t>(v); }

// OpenCV's computeResizeAreaTab for one channel, grouped by destination index: the taps of
// destination d are first[d] .. first[d + 1] - 1, in the table's order.
struct AreaTaps {
  std::vector<int> first, source;
  std::vector<float> alpha;
};

AreaTaps area_taps(int ssize, int dsize, double scale) {
  AreaTaps t;
  t.first.reserve(static_cast<size_t>(dsize) + 1);
  for (int dx = 0; dx < dsize; ++dx) {
    t.first.push_back(static_cast<int>(t.source.size()));
    const double fsx1 = dx * scale;
    const double fsx2 = fsx1 + scale;
    const double cell_width = std::min(scale, ssize - fsx1);
    int sx1 = static_cast<int>(std::ceil(fsx1)), sx2 = static_cast<int>(std::floor(fsx2));
    sx2 = std::min(sx2, ssize - 1);
    sx1 = std::min(sx1, sx2);
    if (sx1 - fsx1 > 1e-3) {
      t.source.push_back(sx1 - 1);
      t.alpha.push_back(static_cast<float>((sx1 - fsx1) / cell_width));
    }
    for (int sx = sx1; sx < sx2; ++sx) {
      t.source.push_back(sx);
      t.alpha.push_back(static_cast<float>(1.0 / cell_width));
    }
    if (fsx2 - sx2 > 1e-3) {
      t.source.push_back(sx2);
      t.alpha.push_back(
          static_cast<float>(std::min(std::min(fsx2 - sx2, 1.), cell_width) / cell_width));
    }
  }
  t.first.push_back(static_cast<int>(t.source.size()));
  return t;
}

// One source row through the horizontal taps: buf[d] = ((0 + S[s0] a0) + S[s1] a1) + ...
void area_row(const std::uint8_t* s, const AreaTaps& x, float* buf) {
  const int dsize = static_cast<int>(x.first.size()) - 1;
  for (int d = 0; d < dsize; ++d) {
    float acc = 0.f;
    for (int k = x.first[static_cast<size_t>(d)]; k < x.first[static_cast<size_t>(d) + 1]; ++k) {
      acc +=
          static_cast<float>(s[x.source[static_cast<size_t>(k)]]) * x.alpha[static_cast<size_t>(k)];
    }
    buf[d] = acc;
  }
}

#if defined(HEADLOC_POSE_AREA_AVX2)
// area_row for eight source rows r0 .. r0 + 7 at once, a row per vector lane: the rows are
// transposed (8 x 8 blocks) into columns of eight floats, so that each tap is one vector
// multiply and add, the same products and sums per row and destination as area_row.
// out: 8 rows of dsize floats.
__attribute__((target("avx2"))) void area_rows8_avx2(const cv::Mat& src, int r0, const AreaTaps& x,
                                                     float* columns, float* out) {
  const int cols = src.cols, dsize = static_cast<int>(x.first.size()) - 1;
  int c0 = 0;
  for (; c0 + 8 <= cols; c0 += 8) {
    __m256 v[8];
    for (int l = 0; l < 8; ++l) {
      const __m128i bytes =
          _mm_loadl_epi64(reinterpret_cast<const __m128i*>(src.ptr<std::uint8_t>(r0 + l) + c0));
      v[l] = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(bytes));
    }
    const __m256 t0 = _mm256_unpacklo_ps(v[0], v[1]), t1 = _mm256_unpackhi_ps(v[0], v[1]);
    const __m256 t2 = _mm256_unpacklo_ps(v[2], v[3]), t3 = _mm256_unpackhi_ps(v[2], v[3]);
    const __m256 t4 = _mm256_unpacklo_ps(v[4], v[5]), t5 = _mm256_unpackhi_ps(v[4], v[5]);
    const __m256 t6 = _mm256_unpacklo_ps(v[6], v[7]), t7 = _mm256_unpackhi_ps(v[6], v[7]);
    const __m256 u0 = _mm256_shuffle_ps(t0, t2, 0x44), u1 = _mm256_shuffle_ps(t0, t2, 0xEE);
    const __m256 u2 = _mm256_shuffle_ps(t1, t3, 0x44), u3 = _mm256_shuffle_ps(t1, t3, 0xEE);
    const __m256 u4 = _mm256_shuffle_ps(t4, t6, 0x44), u5 = _mm256_shuffle_ps(t4, t6, 0xEE);
    const __m256 u6 = _mm256_shuffle_ps(t5, t7, 0x44), u7 = _mm256_shuffle_ps(t5, t7, 0xEE);
    float* at = columns + static_cast<size_t>(c0) * 8;
    _mm256_storeu_ps(at + 0, _mm256_permute2f128_ps(u0, u4, 0x20));
    _mm256_storeu_ps(at + 8, _mm256_permute2f128_ps(u1, u5, 0x20));
    _mm256_storeu_ps(at + 16, _mm256_permute2f128_ps(u2, u6, 0x20));
    _mm256_storeu_ps(at + 24, _mm256_permute2f128_ps(u3, u7, 0x20));
    _mm256_storeu_ps(at + 32, _mm256_permute2f128_ps(u0, u4, 0x31));
    _mm256_storeu_ps(at + 40, _mm256_permute2f128_ps(u1, u5, 0x31));
    _mm256_storeu_ps(at + 48, _mm256_permute2f128_ps(u2, u6, 0x31));
    _mm256_storeu_ps(at + 56, _mm256_permute2f128_ps(u3, u7, 0x31));
  }
  for (; c0 < cols; ++c0) {
    for (int l = 0; l < 8; ++l) {
      columns[static_cast<size_t>(c0) * 8 + static_cast<size_t>(l)] =
          static_cast<float>(src.ptr<std::uint8_t>(r0 + l)[c0]);
    }
  }
  alignas(32) float lanes[8];
  for (int d = 0; d < dsize; ++d) {
    __m256 acc = _mm256_setzero_ps();
    for (int k = x.first[static_cast<size_t>(d)]; k < x.first[static_cast<size_t>(d) + 1]; ++k) {
      const __m256 column =
          _mm256_loadu_ps(columns + static_cast<size_t>(x.source[static_cast<size_t>(k)]) * 8);
      acc = _mm256_add_ps(acc,
                          _mm256_mul_ps(column, _mm256_set1_ps(x.alpha[static_cast<size_t>(k)])));
    }
    _mm256_store_ps(lanes, acc);
    for (int l = 0; l < 8; ++l) {
      out[static_cast<size_t>(l) * static_cast<size_t>(dsize) + static_cast<size_t>(d)] = lanes[l];
    }
  }
}
#endif

// Every source row through the horizontal taps: src.rows x dsize floats.
void area_rows(const cv::Mat& src, const AreaTaps& x, std::vector<float>& out) {
  const auto dsize = static_cast<size_t>(x.first.size() - 1);
  out.resize(static_cast<size_t>(src.rows) * dsize);
  int r = 0;
#if defined(HEADLOC_POSE_AREA_AVX2)
  if (__builtin_cpu_supports("avx2")) {
    std::vector<float> columns(static_cast<size_t>(src.cols) * 8);
    for (; r + 8 <= src.rows; r += 8) {
      area_rows8_avx2(src, r, x, columns.data(), out.data() + static_cast<size_t>(r) * dsize);
    }
  }
#endif
  for (; r < src.rows; ++r) {
    area_row(src.ptr<std::uint8_t>(r), x, out.data() + static_cast<size_t>(r) * dsize);
  }
}

HEADLOC_POSE_CLONES
void scaled_row(const float* buf, float beta, int n, float* sum) {
  for (int d = 0; d < n; ++d) sum[d] = beta * buf[d];
}

HEADLOC_POSE_CLONES
void add_scaled_row(const float* buf, float beta, int n, float* sum) {
  for (int d = 0; d < n; ++d) sum[d] += beta * buf[d];
}

}  // namespace

void pose_grey_window_reference(const cv::Mat& left, cv::Size size, cv::Point2f centre,
                                cv::Mat& grey) {
  cv::Mat patch;
  cv::getRectSubPix(left, size, centre, patch);
  if (patch.channels() == 3) {
    cv::cvtColor(patch, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = patch;
  }
}

void pose_grey_window(const cv::Mat& left, cv::Size size, cv::Point2f centre, cv::Mat& grey) {
  const int cn = left.channels();
  CV_Assert(left.depth() == CV_8U && (cn == 1 || cn == 3));
  // getRectSubPix's corner, fraction and weights, in its float operations.
  cv::Point2f c = centre;
  c.x -= static_cast<float>(size.width - 1) * 0.5f;
  c.y -= static_cast<float>(size.height - 1) * 0.5f;
  const int ix = cvFloor(c.x), iy = cvFloor(c.y);
  if (!(0 <= ix && ix < left.cols - size.width && 0 <= iy && iy < left.rows - size.height) ||
      size.width <= 0 || size.height <= 0) {
    pose_grey_window_reference(left, size, centre, grey);
    return;
  }
  const float a = c.x - static_cast<float>(ix), b = c.y - static_cast<float>(iy);
  const auto fixed = [](float w) { return cvRound(w * static_cast<float>(1 << kSubpixShift)); };
  const int a11 = fixed((1.f - a) * (1.f - b)), a12 = fixed(a * (1.f - b));
  const int a21 = fixed((1.f - a) * b), a22 = fixed(a * b);
  // The bilinear patch, then OpenCV's own grey conversion of it (exactly the reference's).
  cv::Mat patch(size, left.type());
  for (int i = 0; i < size.height; ++i) {
    const std::uint8_t* r0 = left.ptr<std::uint8_t>(iy + i) + static_cast<ptrdiff_t>(ix) * cn;
    const std::uint8_t* r1 = left.ptr<std::uint8_t>(iy + i + 1) + static_cast<ptrdiff_t>(ix) * cn;
    subpix_row(r0, r1, size.width * cn, cn, a11, a12, a21, a22, patch.ptr<std::uint8_t>(i));
  }
  if (cn == 3) {
    cv::cvtColor(patch, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = patch;
  }
}

void pose_resize_area_reference(const cv::Mat& src, cv::Size size, cv::Mat& dst) {
  cv::resize(src, dst, size, 0, 0, cv::INTER_AREA);
}

void pose_resize_area(const cv::Mat& src, cv::Size size, cv::Mat& dst) {
  // cv::resize's choice of path (hal::resize): the scale from the sizes, the fast (integer) area
  // path within DBL_EPSILON of an integer.
  if (src.type() != CV_8UC1 || src.empty() || size.width <= 0 || size.height <= 0 ||
      src.size() == size) {
    pose_resize_area_reference(src, size, dst);
    return;
  }
  const double inv_x = static_cast<double>(size.width) / src.cols;
  const double inv_y = static_cast<double>(size.height) / src.rows;
  const double scale_x = 1. / inv_x, scale_y = 1. / inv_y;
  const int iscale_x = cv::saturate_cast<int>(scale_x), iscale_y = cv::saturate_cast<int>(scale_y);
  const bool fast =
      std::abs(scale_x - iscale_x) < DBL_EPSILON && std::abs(scale_y - iscale_y) < DBL_EPSILON;
  if (fast || scale_x < 1 || scale_y < 1) {
    pose_resize_area_reference(src, size, dst);
    return;
  }
  const AreaTaps x = area_taps(src.cols, size.width, scale_x);
  const AreaTaps y = area_taps(src.rows, size.height, scale_y);
  dst.create(size, CV_8UC1);
  const int w = size.width;
  std::vector<float> rows, sum(static_cast<size_t>(w));
  area_rows(src, x, rows);
  // ResizeArea_Invoker: rows of the destination in order, each the beta-weighted sum of its
  // source rows' horizontal sums (each source row's sums computed once: a row shared by two
  // destination rows has the same values in both).
  for (int dy = 0; dy < size.height; ++dy) {
    for (int k = y.first[static_cast<size_t>(dy)]; k < y.first[static_cast<size_t>(dy) + 1]; ++k) {
      const auto sy = static_cast<size_t>(y.source[static_cast<size_t>(k)]);
      const float* buf = rows.data() + sy * static_cast<size_t>(w);
      const float beta = y.alpha[static_cast<size_t>(k)];
      if (k == y.first[static_cast<size_t>(dy)]) {
        scaled_row(buf, beta, w, sum.data());
      } else {
        add_scaled_row(buf, beta, w, sum.data());
      }
    }
    auto* d = dst.ptr<std::uint8_t>(dy);
    for (int i = 0; i < w; ++i) d[i] = round_to_u8(sum[static_cast<size_t>(i)]);
  }
}

void pose_rbf_row_reference(const float* x, const cv::Mat& centres, double gamma, double* out) {
  const int k = centres.cols;
  for (int j = 0; j < centres.rows; ++j) {
    const float* c = centres.ptr<float>(j);
    float d2 = 0.f;
    for (int i = 0; i < k; ++i) d2 += (x[i] - c[i]) * (x[i] - c[i]);
    out[j] = std::exp(-gamma * static_cast<double>(d2));
  }
}

namespace {

// The squared distances of pose_rbf_row: eight partial sums per centre (lane l takes the
// components i = l mod 8), combined as ((0+4) + (1+5)) + ((2+6) + (3+7)), then the tail.
HEADLOC_POSE_CLONES
void rbf_distances(const float* x, const float* centres, size_t step, int rows, int k, float* d2) {
  constexpr int kLanes = 8;
  const int whole = k - k % kLanes;
  for (int j = 0; j < rows; ++j) {
    const float* c = centres + static_cast<size_t>(j) * step;
    float acc[kLanes] = {};
    for (int i = 0; i < whole; i += kLanes) {
      for (int l = 0; l < kLanes; ++l) {
        const float d = x[i + l] - c[i + l];
        acc[l] += d * d;
      }
    }
    float s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (int i = whole; i < k; ++i) s += (x[i] - c[i]) * (x[i] - c[i]);
    d2[j] = s;
  }
}

}  // namespace

void pose_rbf_row(const float* x, const cv::Mat& centres, double gamma, double* out) {
  CV_Assert(centres.type() == CV_32FC1);
  std::vector<float> d2(static_cast<size_t>(centres.rows));
  rbf_distances(x, centres.ptr<float>(0), centres.step1(), centres.rows, centres.cols, d2.data());
  for (int j = 0; j < centres.rows; ++j) {
    out[j] = std::exp(-gamma * static_cast<double>(d2[static_cast<size_t>(j)]));
  }
}

void pose_basis_dots_reference(const double* phi, const cv::Mat& weights, double* out) {
  CV_Assert(weights.type() == CV_64FC1);
  for (int c = 0; c < weights.cols; ++c) {
    double sum = 0.0;
    for (int j = 0; j < weights.rows; ++j) sum += phi[j] * weights.at<double>(j, c);
    out[c] = sum;
  }
}

cv::Mat pose_pad_basis_weights(const cv::Mat& weights) {
  CV_Assert(weights.type() == CV_64FC1);
  const int cols = (weights.cols + 7) / 8 * 8;
  cv::Mat padded = cv::Mat::zeros(weights.rows, std::max(cols, 8), CV_64F);
  weights.copyTo(padded.colRange(0, weights.cols));
  return padded;
}

namespace {

HEADLOC_POSE_CLONES
void basis_dots8(const double* phi, const double* w, size_t step, int rows, double* out) {
  constexpr int kLanes = 8;
  double sum[kLanes] = {};
  for (int j = 0; j < rows; ++j) {
    const double* r = w + static_cast<size_t>(j) * step;
    for (int c = 0; c < kLanes; ++c) sum[c] += phi[j] * r[c];
  }
  for (int c = 0; c < kLanes; ++c) out[c] = sum[c];
}

}  // namespace

void pose_basis_dots(const double* phi, const cv::Mat& padded, double* out) {
  CV_Assert(padded.type() == CV_64FC1 && padded.cols % 8 == 0);
  for (int b = 0; b < padded.cols; b += 8) {
    basis_dots8(phi, padded.ptr<double>(0) + b, padded.step1(), padded.rows, out + b);
  }
}

cv::Mat pose_transpose_eigenvectors(const cv::Mat& eigenvectors) {
  CV_Assert(eigenvectors.type() == CV_32FC1);
  const int k = eigenvectors.rows, padded = (k + 7) / 8 * 8;
  cv::Mat t = cv::Mat::zeros(eigenvectors.cols, std::max(padded, 8), CV_32F);
  cv::Mat(eigenvectors.t()).copyTo(t.colRange(0, k));
  return t;
}

namespace {

// Eight components of the projection: GEMMSingleMul's A * B' sums for j .. j + 7.
HEADLOC_POSE_CLONES
void project_block8(const float* xs, const float* evt, size_t step, int n, double* out) {
  constexpr int kLanes = 8;
  double s0[kLanes] = {}, s1[kLanes] = {}, s2[kLanes] = {}, s3[kLanes] = {};
  int i = 0;
  for (; i <= n - 4; i += 4) {
    const float* r0 = evt + static_cast<size_t>(i) * step;
    const float* r1 = r0 + step;
    const float* r2 = r1 + step;
    const float* r3 = r2 + step;
    const double a0 = static_cast<double>(xs[i]), a1 = static_cast<double>(xs[i + 1]);
    const double a2 = static_cast<double>(xs[i + 2]), a3 = static_cast<double>(xs[i + 3]);
    for (int c = 0; c < kLanes; ++c) {
      s0[c] += a0 * static_cast<double>(r0[c]);
      s1[c] += a1 * static_cast<double>(r1[c]);
      s2[c] += a2 * static_cast<double>(r2[c]);
      s3[c] += a3 * static_cast<double>(r3[c]);
    }
  }
  for (; i < n; ++i) {
    const float* r = evt + static_cast<size_t>(i) * step;
    const double a = static_cast<double>(xs[i]);
    for (int c = 0; c < kLanes; ++c) s0[c] += a * static_cast<double>(r[c]);
  }
  for (int c = 0; c < kLanes; ++c) out[c] = s0[c] + s1[c] + s2[c] + s3[c];
}

HEADLOC_POSE_CLONES_V4
void back_project(const float* coeffs, int k, const float* ev, size_t step, int n, double* acc) {
  for (int j = 0; j < n; ++j) acc[j] = 0.0;
  for (int i = 0; i < k; ++i) {
    const double a = static_cast<double>(coeffs[i]);
    const float* r = ev + static_cast<size_t>(i) * step;
    for (int j = 0; j < n; ++j) acc[j] += a * static_cast<double>(r[j]);
  }
}

}  // namespace

void pose_project_row(const float* xs, const cv::Mat& eigenvectors_t, int k, float* out) {
  CV_Assert(eigenvectors_t.type() == CV_32FC1 && eigenvectors_t.cols % 8 == 0 &&
            k <= eigenvectors_t.cols);
  double block[8];
  for (int j = 0; j < k; j += 8) {
    project_block8(xs, eigenvectors_t.ptr<float>(0) + j, eigenvectors_t.step1(),
                   eigenvectors_t.rows, block);
    for (int c = 0; c < 8 && j + c < k; ++c) out[j + c] = static_cast<float>(block[c]);
  }
}

void pose_back_project_row(const float* coeffs, const cv::Mat& eigenvectors, float* out) {
  CV_Assert(eigenvectors.type() == CV_32FC1);
  std::vector<double> acc(static_cast<size_t>(eigenvectors.cols));
  back_project(coeffs, eigenvectors.rows, eigenvectors.ptr<float>(0), eigenvectors.step1(),
               eigenvectors.cols, acc.data());
  for (int j = 0; j < eigenvectors.cols; ++j)
    out[j] = static_cast<float>(acc[static_cast<size_t>(j)]);
}

void pose_project_row_reference(const cv::Mat& xs, const cv::Mat& eigenvectors, cv::Mat& out) {
  out = xs * eigenvectors.t();
}

void pose_back_project_row_reference(const cv::Mat& coeffs, const cv::Mat& eigenvectors,
                                     cv::Mat& out) {
  out = coeffs * eigenvectors;
}

}  // namespace headloc
