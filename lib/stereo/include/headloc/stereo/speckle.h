// The speckle filter of the disparity engine: measured regions that are too small are dropped as
// mismatches. A region is a 4-connected set of finite pixels whose neighbours differ by at most
// `range` px, compared as OpenCV's filterSpeckles compares them, on 1/16 px fixed point
// (round(16 d)); regions of at most max_size pixels become +inf.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {
namespace detail {
struct StageKernels;
}

// The reference: OpenCV's cv::filterSpeckles on the fixed-point copy. disparity: CV_32FC1, +inf
// invalid, changed in place.
void reference_filter_speckles(cv::Mat& disparity, int max_size, float range);

// The per-frame version: one pass over the pixels labels horizontal runs and joins vertically
// touching runs with a union-find, a second pass over the runs clears the small regions. Keeps its
// buffers between calls. Agrees exactly with reference_filter_speckles (tests). Its row kernel
// (AVX2 or the plain loops, HEADLOC_SIMD) is chosen when it is made, as the engine's.
class SpeckleFilter {
 public:
  SpeckleFilter();
  void apply(cv::Mat& disparity, int max_size, float range);

 private:
  struct Run {
    int y, x_begin, x_end;  // [x_begin, x_end)
  };
  int find(int i);
  const detail::StageKernels* kernels_;  // the fused row kernel's choice (stage_kernels.h)
  std::vector<Run> runs_;
  std::vector<int> parent_, size_;
  std::vector<int> run_above_, run_here_;  // per column: the run of a valid pixel
  std::vector<int16_t> fixed_above_, fixed_here_;
  std::vector<uint8_t> link_;  // per column: 1 where the pixel joins the one above
  // per column: 1 where a linked column starts a new (run above, run here) pair; 8 sentinels
  std::vector<uint8_t> join_;
  // per column, with 8 sentinel bytes of 1 after the row: 1 where the pixel is valid, and 1
  // where no run continues into it from the left (invalid, or a step of more than the range)
  std::vector<uint8_t> valid_, run_break_;
  // The same three masks as bits (16 columns an element) for the fused kernel (stage_kernels.h),
  // and run_break of the row above; the bits from the width on set, and 64 more of ones
  std::vector<uint16_t> valid_bits_, break_bits_, break_above_bits_, join_bits_;
};

}  // namespace headloc
