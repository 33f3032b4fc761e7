// The interest operator of refinement (a) (stereo-color-face-localization.txt eq. 7).
//
// With S the k x k block sums of the image, the four masks W1..W4 of eq. 7 give the directional
// differences at pixel p = (x, y):
//   W1: S(x-k, y-k) - S(x+k, y+k)   W2: S(x, y-k) - S(x, y+k)
//   W3: S(x+k, y-k) - S(x-k, y+k)   W4: S(x+k, y) - S(x-k, y)
// The seed rejects p when min_j |I * W_j| <= t. Taken pixel by pixel this rejects every pixel on a
// straight edge, and it ignores that SAD matches whole windows; as in Moravec's operator, which the
// seed names for k = 1, we sum each |I * W_j| over the SAD window first, then take the minimum:
//   interest(p) = min_j mean_{q in B x B window at p} |(I * W_j)(q)| / k^2   (grey levels)
// and keep p when interest(p) > t. Pixels whose masks leave the image are kept (no evidence).
#pragma once

#include <opencv2/core.hpp>

namespace headloc {
namespace detail {
struct StageKernels;
}

struct InterestOptions {
  int k = 1;            // block side of the masks; a power of 3: 1, 3, 9 or 27
  float threshold = 1;  // t, mean grey levels per pixel; <= 0 keeps every pixel
  int window = 9;       // side of the averaging window (the SAD block), odd, >= 1
  void validate() const;
};

// interest(p) as CV_32FC1 (see above) for an 8-bit grey image. The plain, obviously correct
// version: float images, for tests and pictures.
cv::Mat interest_response(const cv::Mat& gray, const InterestOptions& options);

// Keep-mask: CV_8UC1, 255 where interest(p) > t, 0 where rejected (from interest_response).
void interest_mask(const cv::Mat& gray, const InterestOptions& options, cv::Mat& mask);

// The same mask for the per-frame path: integer window sums compared with t B^2 k^2, buffers kept
// between calls (no allocation once sized). Agrees exactly with interest_mask (tests).
class InterestOperator {
 public:
  explicit InterestOperator(const InterestOptions& options);
  void compute(const cv::Mat& gray, cv::Mat& mask);

 private:
  void compute_k1(const cv::Mat& gray, cv::Mat& mask);
  InterestOptions options_;
  const detail::StageKernels* kernels_;  // the row kernel (AVX2 or plain, stage_kernels.h)
  cv::Mat block_, diff_, sum_, min_sum_;
  // k = 1: ring of the rows of differences, running column sums (border-replicated columns)
  cv::Mat diff_ring_, colsum_;
};

}  // namespace headloc
