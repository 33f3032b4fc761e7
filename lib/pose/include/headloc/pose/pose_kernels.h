// The per-head kernels of the pose estimator (docs/pose.md, "Speed"), each beside the plain
// reference it must agree with *exactly* (tests/pose/pose_kernels_test.cc): the fast versions
// repeat the references' integer and float operations in the same order, only without their
// overheads (OpenCV's getRectSubPix computes every pixel of a window inside the image twice;
// resize's area path goes through a table per source pixel; the matrix expressions allocate),
// so the shipped model's answers do not change by a bit.
#pragma once

#include <opencv2/core.hpp>

namespace headloc {

// The grey head window: size pixels around centre (the left image's pixels, bilinear, border
// pixels repeated where it leaves the image) as cv::getRectSubPix on the 8-bit image followed by
// cv::cvtColor(BGR2GRAY) for a BGR image. left: CV_8UC1 or CV_8UC3. The fast one computes the
// bilinear patch in getRectSubPix's fixed point (weights rounded to 2^-16) once per pixel, then
// calls cvtColor; windows that reach outside the image take the reference path.
void pose_grey_window(const cv::Mat& left, cv::Size size, cv::Point2f centre, cv::Mat& grey);
void pose_grey_window_reference(const cv::Mat& left, cv::Size size, cv::Point2f centre,
                                cv::Mat& grey);

// cv::resize(src, dst, size, 0, 0, cv::INTER_AREA) of an 8-bit grey image: OpenCV's general area
// path (float weights per source pixel and row, summed in its order, rounded to nearest even)
// on one thread. Integer scales (OpenCV's fast area path), enlargements and other types call
// cv::resize.
void pose_resize_area(const cv::Mat& src, cv::Size size, cv::Mat& dst);
void pose_resize_area_reference(const cv::Mat& src, cv::Size size, cv::Mat& dst);

// The kernel ridge basis of one row: out[j] = exp(-gamma |x - c_j|^2) for the rows c_j of centres
// (m x k CV_32F), x of k floats. pose_rbf_row sums the squares in eight partial sums (one AVX2
// register where the processor has it, the same sums in the same order otherwise);
// pose_rbf_row_reference is the plain loop (they differ by float rounding only).
void pose_rbf_row(const float* x, const cv::Mat& centres, double gamma, double* out);
void pose_rbf_row_reference(const float* x, const cv::Mat& centres, double gamma, double* out);

// Dot products of a basis row phi (weights.rows doubles) with every column of weights (CV_64F),
// each column summed in the order of j from 0: out[c] = sum_j phi[j] w[j][c].
// pose_basis_dots_reference goes column by column; pose_basis_dots takes weights whose column
// count is a multiple of 8 (pose_pad_basis_weights: zero columns appended) and sums eight columns
// in one pass (vector lanes), each column's sum in the same order.
void pose_basis_dots_reference(const double* phi, const cv::Mat& weights, double* out);
cv::Mat pose_pad_basis_weights(const cv::Mat& weights);
void pose_basis_dots(const double* phi, const cv::Mat& padded, double* out);

// The PCA projection of one standardised row xs (n floats) on the k eigenvectors, as
// cv::gemm(xs, eigenvectors, 1, noArray(), 0, out, GEMM_2_T) computes it for one row (OpenCV's
// GEMMSingleMul: each component a double sum in four partial sums over i mod 4, ((s0 + s1) + s2)
// + s3, then float). eigenvectors_t: the n x k' transposed eigenvectors, k' = k rounded up to 8
// (pose_transpose_eigenvectors: zero columns appended); out: k floats.
cv::Mat pose_transpose_eigenvectors(const cv::Mat& eigenvectors);
void pose_project_row(const float* xs, const cv::Mat& eigenvectors_t, int k, float* out);
// The back projection coeffs * eigenvectors (k x n CV_32F) as cv::gemm computes it for one row:
// each of the n values a double sum over the k components in order, then float.
void pose_back_project_row(const float* coeffs, const cv::Mat& eigenvectors, float* out);
// The references: cv::gemm itself.
void pose_project_row_reference(const cv::Mat& xs, const cv::Mat& eigenvectors, cv::Mat& out);
void pose_back_project_row_reference(const cv::Mat& coeffs, const cv::Mat& eigenvectors,
                                     cv::Mat& out);

}  // namespace headloc
