// Optimised inner loops of the head locator's verification, each next to the plain reference it
// replaced; tests/head/head_kernels_test.cc checks that both give the same bits. None of them
// changes what is measured: the same floating-point operations in the same order per value, only
// several values at a time (SSE2, the x86-64 baseline; no fused multiply-add) and without the
// data-dependent branches the profile showed (docs/monitor.md, "Measured 2026-12-24 15:50").
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

// The disparity the verification reads: `disparity` (CV_32FC1) where `valid` (CV_8UC1, same
// size) is non-zero, +infinity elsewhere, into `out` (reallocated only when its size or type
// differs). An empty `valid` copies the disparity. The reference is OpenCV's
// `out = disparity.clone(); out.setTo(inf, valid == 0)`.
void measured_disparity(const cv::Mat& disparity, const cv::Mat& valid, cv::Mat& out);
void measured_disparity_reference(const cv::Mat& disparity, const cv::Mat& valid, cv::Mat& out);

// measure_level's test of one row of its sampling grid (head_stages.h): the points
// u = u0, u0 + step, ... <= u1 of row v of a disparity row `d` (null: the row is outside the
// image, no point counts), each back-projected with the camera, taken relative to the head's
// centre c3 and split along `up` into a rise and a horizontal distance r; the count of the points
// with a valid disparity (finite, > 0), u_first <= u < cols, 0.17 <= r <= 0.32 m and
// -0.10 < rise < 0.06 m.
struct LevelRowTest {
  double f = 0, cx = 0, cy = 0, fb = 0;  // LocatorCamera
  cv::Vec3d c3, up;                      // the head's centre (left camera, m), the floor's up
  int u_first = 0, cols = 0;             // the first reliable column, the image width
};
long long count_level_points(const float* d, int v, int u0, int u1, int step,
                             const LevelRowTest& t);
long long count_level_points_reference(const float* d, int v, int u0, int u1, int step,
                                       const LevelRowTest& t);
namespace detail {
// What count_level_points runs: the AVX version where the processor has AVX, else SSE2 (two
// points a vector). Exposed for the test, which compares each with the reference.
bool level_points_use_avx();
long long count_level_points_sse2(const float* d, int v, int u0, int u1, int step,
                                  const LevelRowTest& t);
#if defined(__x86_64__)
long long count_level_points_avx(const float* d, int v, int u0, int u1, int step,
                                 const LevelRowTest& t);
#endif
}  // namespace detail

// Order statistics of n positive floats (the in-slice disparities of measure_centre): for each
// of the `count` 0-based ranks (each < n, any order), out[i] = the value std::nth_element would
// put at ranks[i]. Every value must lie in (lo, hi] with 0 <= lo < hi finite (else the
// reference runs). The values are bucketed by their bits (for positive floats the bits order as
// the values do): one counting pass, then only the buckets that hold a wanted rank are gathered
// and selected in. v is not changed; scratch is reused between calls. The reference: a copy and
// std::nth_element for each rank.
void select_positive_ranks(const float* v, std::size_t n, float lo, float hi,
                           const std::size_t* ranks, std::size_t count, float* out,
                           std::vector<std::uint32_t>& scratch);
void select_positive_ranks_reference(const float* v, std::size_t n, const std::size_t* ranks,
                                     std::size_t count, float* out);

// The k-th smallest (0-based, k < n) of a few values (measure_shape's cell samples, n <= 25),
// the value std::nth_element puts at k: the one with at most k values below it and more than k
// at or below it, found by counting (no branch on the data; nth_element's mispredicted ones were
// most of measure_shape's time). NaN-free input. The reference: a copy and std::nth_element.
float small_kth_smallest(const float* values, int n, int k);
float small_kth_smallest_reference(const float* values, int n, int k);

// std::nextafter(x, +infinity) from the bits, without the library call (the verifier's bound,
// head_verifier.cc, takes it at every right branch of every tree; the call was a tenth of its
// time). The reference is std::nextafter.
double next_up(double x);

// The residuals of the photometric surface fit (surface_fit.cc) at theta = (a0, a1, a2, k, gain,
// bias): for each pixel i of px (its basis functions phi[i] = (1, du, dv, rho^2), its left value
// left_value[i]), d = a . phi, the match x = px.x - d - origin.x on row px.y - origin.y of the
// right crop (CV_32FC1 right_grey and its x-derivative right_dx, same size); pixels whose
// x0 = floor(x) or x0 + 1 leaves the crop, or whose row does, are skipped. For the j-th used
// pixel: right_value[j] and right_dx[j] bilinear at x, r[j] = left_value[i] - (gain
// right_value[j] + bias), index[j] = i. Returns the count used. The AVX2 version (4 pixels a
// step, runtime dispatch) computes every value with the reference's operations in its order.
struct SurfaceResidualInput {
  const cv::Point* px = nullptr;
  const cv::Vec4d* phi = nullptr;
  const double* left_value = nullptr;
  int n = 0;
  const cv::Mat* right_grey = nullptr;
  const cv::Mat* right_dx = nullptr;
  cv::Point origin;               // the right crop's top-left in the image
  const double* theta = nullptr;  // 6 values
};
struct SurfaceResidualOutput {
  double* r = nullptr;
  double* right_value = nullptr;
  double* right_dx = nullptr;
  int* index = nullptr;  // each of n entries (at most n are written)
};
int surface_residuals(const SurfaceResidualInput& in, const SurfaceResidualOutput& out);
int surface_residuals_reference(const SurfaceResidualInput& in, const SurfaceResidualOutput& out);
namespace detail {
bool surface_residuals_use_avx2();
#if defined(__x86_64__)
int surface_residuals_avx2(const SurfaceResidualInput& in, const SurfaceResidualOutput& out);
#endif
}  // namespace detail

// The Gauss-Newton normal equations of the photometric surface fit (surface_fit.cc) with Huber
// weights w = min(1, c / |r|): for each used pixel j (phi[index[j]] its basis functions, r[j]
// its residual, right_value[j] and right_dx[j] the right image and its x-derivative there),
// J_j = (-gain R_x phi_0..3, R, 1), h += w J_j^T J_j (upper triangle, b >= a; the rest is left
// as it was), g += w J_j r_j, wsum += w, wss += w r_j^2; summed in increasing j.
struct HuberNormalSums {
  double h[6][6] = {};
  double g[6] = {};
  double wsum = 0, wss = 0;
};
void huber_normal_sums(const cv::Vec4d* phi, const int* index, const double* r,
                       const double* right_value, const double* right_dx, std::size_t n,
                       double gain, double c, HuberNormalSums& out);
void huber_normal_sums_reference(const cv::Vec4d* phi, const int* index, const double* r,
                                 const double* right_value, const double* right_dx, std::size_t n,
                                 double gain, double c, HuberNormalSums& out);

}  // namespace headloc
