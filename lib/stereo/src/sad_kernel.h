// Internal: the row kernel of the SAD matcher, compiled once per instruction set
// (sad_kernel_generic.cc from the plain loops of sad_kernel_impl.h, sad_kernel_avx2.cc with
// intrinsics) and chosen at run time. The plain reference implementation is sad_reference.cc; tests
// check that every compiled variant agrees with it exactly.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace headloc::detail {

struct SadParams {
  int max_disparity;   // D: disparities 0..D-1
  int radius;          // r = (B - 1) / 2
  float lr_tolerance;  // < 0 disables the left-right check
  float uniqueness;    // 0 disables the uniqueness test
  bool subpixel;
};

// Working memory of one band (one thread); sized by ensure().
struct SadScratch {
  cv::Mat colsum;   // CV_16UC1, D x W: column sums of |L - R| over the B rows of the window
  cv::Mat cost;     // CV_16UC1, D x W: window sums C(x, d) for the current row
  cv::Mat row_pad;  // CV_8UC1, 2 x (W + D + 1): padded right rows (generic kernel)
  cv::Mat rows;     // CV_8UC1, 5 x (W + 32): zero-padded image rows (AVX2 kernel)
  cv::Mat best;     // CV_16UC1, 5 x W: left best cost, left best d, right best cost,
                    // right best d, second-best cost (uniqueness)
  void ensure(int width, int max_disparity);
};

// Computes rows [y_begin, y_end) of the disparity (r <= y_begin, y_end <= H - r) into disparity
// (CV_32FC1, H x W). left, right: CV_8UC1 rectified images of the same size. interest: CV_8UC1
// mask (0 = reject) or empty. Columns without a full window, and rejected pixels, get +inf.
using SadBandFn = void (*)(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                           const SadParams& params, int y_begin, int y_end, SadScratch& scratch,
                           cv::Mat& disparity);

void sad_band_generic(const cv::Mat&, const cv::Mat&, const cv::Mat&, const SadParams&, int, int,
                      SadScratch&, cv::Mat&);
void sad_band_avx2(const cv::Mat&, const cv::Mat&, const cv::Mat&, const SadParams&, int, int,
                   SadScratch&, cv::Mat&);

// The best variant this processor runs ("avx2" or "generic"), or the one named by the
// environment variable HEADLOC_SIMD when it is set and supported.
SadBandFn select_sad_band(const char** name = nullptr);

}  // namespace headloc::detail
