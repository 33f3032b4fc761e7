// The plain loops of stage_kernels.h (the reference the AVX2 variants are tested against) and the
// run-time choice between them.
#include "stage_kernels.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <limits>

namespace headloc::detail {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// The window sums slide along the row (add the entering column, subtract the leaving one).
void interest_row_generic(const uint16_t* const v[4], int w, int radius, bool edge_row,
                          int keep_above, uint8_t* mask) {
  int sum[4] = {0, 0, 0, 0};
  for (int j = 0; j < 4; ++j)
    for (int i = -radius; i <= radius; ++i) sum[j] += v[j][i];
  for (int x = 0; x < w; ++x) {
    if (x > 0)
      for (int j = 0; j < 4; ++j) sum[j] += v[j][x + radius] - v[j][x - radius - 1];
    const bool edge_column = x == 0 || x == w - 1;
    int s = 65535;
    if (edge_row) {
      if (!edge_column) s = sum[3];
    } else if (edge_column) {
      s = sum[1];
    } else {
      s = std::min(std::min(sum[0], sum[1]), std::min(sum[2], sum[3]));
    }
    mask[x] = s > keep_above ? 255 : 0;
  }
}

void difference_slide_generic(const uint8_t* __restrict a, const uint8_t* __restrict c, int x0,
                              int x1, int w, const uint8_t* __restrict leave,
                              uint8_t* __restrict enter, uint16_t* __restrict sum) {
  const auto add = [&](int x, int d) {
    enter[x] = static_cast<uint8_t>(d);
    sum[x] = static_cast<uint16_t>(sum[x] + d - leave[x]);
  };
  for (int x = 0; x < std::min(x0, w); ++x) add(x, 0);
  for (int x = x0; x < x1; ++x) add(x, std::max(a[x], c[x]) - std::min(a[x], c[x]));
  for (int x = std::max(x0, x1); x < w; ++x) add(x, 0);
}

void x_sobel_row_generic(const uint8_t* up, const uint8_t* mid, const uint8_t* down, int w, int cap,
                         int shift, uint8_t* out) {
  const auto at = [&](int x) {
    const int xm = std::max(x - 1, 0), xp = std::min(x + 1, w - 1);
    const int s = (up[xp] - up[xm]) + 2 * (mid[xp] - mid[xm]) + (down[xp] - down[xm]);
    return static_cast<uint8_t>(std::clamp(s >> shift, -cap, cap) + cap);
  };
  if (w < 3) {
    for (int x = 0; x < w; ++x) out[x] = at(x);
    return;
  }
  out[0] = at(0);
  for (int x = 1; x < w - 1; ++x) {
    const int s =
        (up[x + 1] - up[x - 1]) + 2 * (mid[x + 1] - mid[x - 1]) + (down[x + 1] - down[x - 1]);
    out[x] = static_cast<uint8_t>(std::clamp(s >> shift, -cap, cap) + cap);
  }
  out[w - 1] = at(w - 1);
}

int valid_row_generic(const float* disparity, int w, uint8_t* valid) {
  int n = 0;
  for (int x = 0; x < w; ++x) {
    const bool measured = disparity[x] != kInf;
    valid[x] = measured ? 255 : 0;
    n += measured ? 1 : 0;
  }
  return n;
}

int confidence_row_generic(const uint16_t* best, const uint16_t* second, const uint8_t* valid,
                           int w, float threshold, float* confidence, uint8_t* confident) {
  int n = 0;
  for (int x = 0; x < w; ++x) {
    const float a = static_cast<float>(best[x]), b = static_cast<float>(second[x]);
    const float c = valid[x] != 0 && second[x] != 0xFFFF ? (b - a) / (b + 1.0f) : 0.0f;
    confidence[x] = c;
    const bool keep = valid[x] != 0 && c >= threshold;
    confident[x] = keep ? 255 : 0;
    n += keep ? 1 : 0;
  }
  return n;
}

int measured_count_generic(const float* p, int w) {
  int n = 0;
  for (int x = 0; x < w; ++x) n += p[x] != kInf ? 1 : 0;
  return n;
}

}  // namespace

const StageKernels& generic_stage_kernels() {
  static const StageKernels k{interest_row_generic,
                              difference_slide_generic,
                              x_sobel_row_generic,
                              valid_row_generic,
                              confidence_row_generic,
                              measured_count_generic,
                              nullptr,
                              "generic"};
  return k;
}

const StageKernels& select_stage_kernels() {
  const char* forced = std::getenv("HEADLOC_SIMD");
  if (forced != nullptr && std::strcmp(forced, "generic") == 0) return generic_stage_kernels();
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  __builtin_cpu_init();
  // stage_kernels_avx2.cc is built with -mavx2 -mpopcnt: both must be there (a virtual machine
  // can hide either).
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt"))
    return avx2_stage_kernels();
#endif
  return generic_stage_kernels();
}

}  // namespace headloc::detail
