// What the stereo tests share: the kernel choice for one scope and random disparity maps with
// holes (the speckle filter's and the mask kernels' inputs).
#pragma once

#include <cstdlib>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/stereo/disparity.h"

namespace headloc::stereo_test {

// HEADLOC_SIMD=name (avx512, avx2, generic) until the end of the scope.
class ScopedSimd {
 public:
  explicit ScopedSimd(const char* name) { setenv("HEADLOC_SIMD", name, 1); }
  ~ScopedSimd() { unsetenv("HEADLOC_SIMD"); }
  ScopedSimd(const ScopedSimd&) = delete;
  ScopedSimd& operator=(const ScopedSimd&) = delete;
};

// Whether this processor runs the kernels HEADLOC_SIMD=name asks for (the library's dispatch
// falls back to another kernel otherwise, and a comparison would then test that one twice):
// avx2 needs AVX2, BMI2 and POPCNT (the flags the AVX2 files are built with), avx512 also
// AVX-512 F, BW and VL.
inline bool cpu_runs(const char* name) {
  __builtin_cpu_init();
  const std::string n = name;
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("bmi2") &&
                    __builtin_cpu_supports("popcnt");
  if (n == "avx2") return avx2;
  if (n == "avx512")
    return avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
           __builtin_cpu_supports("avx512vl");
  return true;
}

// An h x w CV_32FC1 map of uniform values in [0, max_value) with a random share (0-60%) of its
// pixels kInvalidDisparity.
inline cv::Mat random_disparity_with_holes(cv::RNG& rng, int h, int w, double max_value) {
  cv::Mat d(h, w, CV_32FC1);
  rng.fill(d, cv::RNG::UNIFORM, 0.0, max_value);
  const double hole_share = rng.uniform(0.0, 0.6);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (rng.uniform(0.0, 1.0) < hole_share) d.at<float>(y, x) = kInvalidDisparity;
  return d;
}

}  // namespace headloc::stereo_test
