// Internal: the row kernels of the disparity stage outside the SAD matcher (the interest operator's
// window sums, the x-Sobel prefilter, the masks and counts after matching), each as a plain loop
// (stage_kernels.cc, the reference) and with AVX2 intrinsics (stage_kernels_avx2.cc), chosen at
// run time like the SAD kernels: AVX2 where the processor has it, the plain loops with
// HEADLOC_SIMD=generic. Both give the same bytes (tests/stereo/stage_kernels_test.cc).
#pragma once

#include <cstdint>

namespace headloc::detail {

// One row of the interest operator's keep-mask (k = 1) from the four directions' column sums,
// each held with `radius` border-replicated values on both sides (v[j] points at column 0, and
// v[j][-radius .. w + radius) is readable). S_j(x) = sum_{|i| <= radius} v[j][x + i] (the window
// sum, below 2^16); edge_row: the row has no row above or below it, so only W4 (j = 3) counts,
// and at x = 0 and w - 1 nothing does; otherwise every direction counts inside and only W2
// (j = 1) at x = 0 and w - 1. mask[x] = 255 where the minimum of the counted sums is above
// keep_above (65535 where none counts), else 0.
using InterestRowFn = void (*)(const uint16_t* const v[4], int w, int radius, bool edge_row,
                               int keep_above, uint8_t* mask);

// The entering row of one direction's differences and the running column sum moved down a row:
// enter[x] = |a[x] - c[x]| for x in [x0, x1), 0 elsewhere in [0, w); sum[x] += enter[x] - leave[x]
// (16-bit modular arithmetic). a and c are read only in [x0, x1).
using DifferenceSlideFn = void (*)(const uint8_t* a, const uint8_t* c, int x0, int x1, int w,
                                   const uint8_t* leave, uint8_t* enter, uint16_t* sum);

// clamp((up[x+1] - up[x-1]) + 2 (mid[x+1] - mid[x-1]) + (down[x+1] - down[x-1]) >> shift,
// -cap, cap) + cap, the columns replicated at both ends (StereoBM's x-Sobel prefilter).
using XSobelRowFn = void (*)(const uint8_t* up, const uint8_t* mid, const uint8_t* down, int w,
                             int cap, int shift, uint8_t* out);

// valid[x] = 255 where disparity[x] != +inf, else 0; returns the number of such pixels.
using ValidRowFn = int (*)(const float* disparity, int w, uint8_t* valid);

// The confidence of DisparityResult ((c2 - c1) / (c2 + 1) where valid and c2 != 0xFFFF, else 0)
// and confident[x] = 255 where valid and confidence >= threshold, else 0; returns the number of
// confident pixels.
using ConfidenceRowFn = int (*)(const uint16_t* best, const uint16_t* second, const uint8_t* valid,
                                int w, float threshold, float* confidence, uint8_t* confident);

// The number of values of a row other than +inf (kInvalidDisparity).
using MeasuredCountFn = int (*)(const float* p, int w);

// One row of the speckle filter's labelling, fused (speckle.cc; its plain loops are the
// reference), as bit masks (bit x % 16 of element x / 16; the bits of columns >= w in the last
// element written are set): fixed[x] = round(16 d[x]) (-16 where +inf), valid: x is valid,
// run_break: no run continues into x from x - 1 (x = 0, either invalid, or the fixed values differ
// by more than max_diff), join: x links to the row above (both valid, within max_diff) and x - 1
// does not, or a run ends between x - 1 and x in either row (run_break_above, run_break): the
// columns where the plain loops' join_row finds a new pair of runs. For max_diff < 32767 (the
// plain loops run otherwise); null where they always run.
using SpeckleRowFn = void (*)(const float* d, const int16_t* fixed_above,
                              const uint16_t* run_break_above, int w, int max_diff, int16_t* fixed,
                              uint16_t* valid, uint16_t* run_break, uint16_t* join);

struct StageKernels {
  InterestRowFn interest_row;
  DifferenceSlideFn difference_slide;
  XSobelRowFn x_sobel_row;
  ValidRowFn valid_row;
  ConfidenceRowFn confidence_row;
  MeasuredCountFn measured_count;
  SpeckleRowFn speckle_row;
  const char* name;  // "avx2" or "generic"
};

// The plain loops.
const StageKernels& generic_stage_kernels();
// AVX2 intrinsics; only where the processor runs AVX2.
const StageKernels& avx2_stage_kernels();
// AVX2 where the processor has it, unless HEADLOC_SIMD=generic; read at each call (cheap).
const StageKernels& select_stage_kernels();

}  // namespace headloc::detail
