#include <cstdint>
#include <cstdlib>
#include <cstring>

#include "sad_kernel.h"

namespace headloc::detail {

void SadScratch::ensure(int width, int max_disparity) {
  // Rows padded to a multiple of 32 elements keep every disparity row aligned for the vector unit.
  const int padded = (width + 31) / 32 * 32;
  if (colsum.rows != max_disparity || colsum.cols != padded) {
    colsum.create(max_disparity, padded, CV_16UC1);
    cost.create(max_disparity, padded, CV_16UC1);
    cost.setTo(0);
  }
  if (row_pad.cols != width + max_disparity + 1)
    row_pad.create(2, width + max_disparity + 1, CV_8UC1);
  if (best.cols != padded) best.create(5, padded, CV_16UC1);
}

bool rows_at_most_127(const cv::Mat& image, int y0, int y1) {
  uint8_t high = 0;
  for (int y = y0; y < y1; ++y) {
    const uint8_t* p = image.ptr<uint8_t>(y);
    uint8_t row_high = 0;
    for (int x = 0; x < image.cols; ++x) row_high |= p[x];
    high |= row_high;
  }
  return high < 128;
}

SadBandFn select_sad_band(const char** name) {
  const char* forced = std::getenv("HEADLOC_SIMD");
  const auto pick = [&](SadBandFn fn, const char* n) {
    if (name != nullptr) *name = n;
    return fn;
  };
  __builtin_cpu_init();
  // The vector kernels are built with -mbmi2 as well: a virtual machine can hide it.
  const bool has_avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("bmi2");
  const bool has_avx512 = has_avx2 && __builtin_cpu_supports("avx512f") &&
                          __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
  if (forced != nullptr) {
    if (std::strcmp(forced, "generic") == 0) return pick(sad_band_generic, "generic");
    if (std::strcmp(forced, "avx2") == 0 && has_avx2) return pick(sad_band_avx2, "avx2");
    if (std::strcmp(forced, "avx512") == 0 && has_avx512) return pick(sad_band_avx512, "avx512");
  }
  if (has_avx512) return pick(sad_band_avx512, "avx512");
  if (has_avx2) return pick(sad_band_avx2, "avx2");
  return pick(sad_band_generic, "generic");
}

}  // namespace headloc::detail
