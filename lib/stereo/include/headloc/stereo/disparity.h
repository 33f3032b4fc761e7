// Dense disparity from a rectified pair: SAD block matching (stereo-color-face-localization.txt
// eq. 6) with the seed's three refinements (interest operator eq. 7, left-right check,
// interpolation) and equiangular sub-pixel refinement.
//
// Output convention (DESIGN.md): float32 pixels, left pixel (x, y) matches right pixel (x - d, y),
// invalid = +inf.
#pragma once

#include <cstdint>
#include <limits>
#include <memory>

#include <opencv2/core.hpp>

namespace headloc {

inline constexpr float kInvalidDisparity = std::numeric_limits<float>::infinity();

// What SAD compares. The seed matches raw grey levels; a gain or offset between the two cameras
// then biases every cost. The x-derivative (Sobel, clipped to +-cap) keeps what matching along rows
// needs and drops what the cameras disagree on.
enum class Prefilter {
  kNone,    // raw grey levels (the seed)
  kXSobel,  // clamp(Sobel_x, -cap, cap) + cap, as StereoBM's prefilter; the default
};

inline constexpr float kDefaultConfidenceThreshold = 0.1325f;

struct DisparityOptions {
  int max_disparity = 64;  // N: disparities 0..N-1 are searched; 1..1024, < image width
  int block = 9;           // B: SAD window side, pixels; odd, 3..15
  Prefilter prefilter = Prefilter::kXSobel;
  int prefilter_cap = 31;  // clip of the x-derivative, grey levels; 1..127
  // The x-derivative is divided by 2^prefilter_shift before the clip; 0..4. 0 is StereoBM's
  // prefilter (best on the Middlebury scenes, docs/stereo.md); 3 (Sobel's gain of 8 on a ramp
  // taken out) is what the workcell pipeline and the monitor run: on rendered cells with a light
  // step of -40% the unscaled derivative made the empty cell look occupied and a person small
  // (tests/monitor/rig_check_test.cc, Presence.*), the divided one does not.
  int prefilter_shift = 0;
  // Sigma of a Gaussian blur of both grey views before the interest operator and the prefilter,
  // pixels; 0 (off) or 0.3..3. Only the matching sees it: the result's costs are of the blurred
  // views, the caller's images are not changed.
  float presmooth_sigma = 0.0f;
  int interest_k = 1;               // k of eq. 7 (block side of the W_j masks); 1, 3, 9 or 27
  float interest_threshold = 0.5f;  // t of eq. 7, grey levels; a pixel is kept if min_j|I*W_j|/k^2
                                    // > t averaged over the SAD window; 0 disables the operator
  bool left_right_check = true;     // refinement (b)
  float left_right_tolerance = 1.0f;  // pixels; |d_left(x) - d_right(x - d)| above this is dropped
  float uniqueness = 0.0f;  // reject when second-best cost (|d - d_best| > 1) < (1+u) * best; 0..1
  int speckle_size = 50;    // connected measured regions (neighbours within speckle_range)
                            // smaller than this many pixels are dropped before
                            // interpolation, as mismatches; pixels, >= 0 (0 = off)
  float speckle_range = 1.0f;  // pixels, > 0
  bool interpolate = true;     // refinement (c): fill holes so the output is dense
  bool subpixel = true;        // equiangular (V) fit through the costs at d-1, d, d+1
  int threads = 2;             // rows are split across this many threads; 1..64
  // A measured pixel is confident when its confidence (see DisparityResult) is at least this;
  // 0..1, 0 keeps every measured pixel. The default was chosen on Tsukuba, Cones and Reindeer so
  // that the confident mask is at most as wrong as StereoBM's valid pixels (docs/stereo.md).
  float confidence_threshold = kDefaultConfidenceThreshold;

  // Throws OptionError naming the field and the value.
  void validate() const;
};

struct DisparityTiming {
  double cost_ms = 0;      // SAD volume and winner-take-all
  double interest_ms = 0;  // presmoothing, then interest operator and prefilter (side by side)
  double refine_ms = 0;    // speckle filter, validity mask
  // With threads > 1 these two run side by side; each is its own job's time.
  double confidence_ms = 0;   // confidence map and confident mask
  double interpolate_ms = 0;  // hole filling
  double total_ms = 0;
};

struct DisparityResult {
  cv::Mat disparity;    // CV_32FC1, final (dense where interpolate is on); +inf where invalid
  cv::Mat measured;     // CV_32FC1, before interpolation; +inf where no measurement survived
  cv::Mat valid;        // CV_8UC1, 255 where measured is finite (the pixel was measured)
  cv::Mat best_cost;    // CV_16UC1, the winner's window SAD (0 in the border without a window)
  cv::Mat second_cost;  // CV_16UC1, the smallest SAD more than one disparity from the winner
                        // (kNoSecondCost where the search had no such candidate)
  // CV_32FC1, 0..1: the cost margin (c2 - c1) / (c2 + 1) of best cost c1 and second_cost c2, the
  // share by which the best rival disparity is worse (StereoBM's uniqueness test, as a number).
  // 0 where the pixel was not measured or had no rival. Higher is more likely right: ranking the
  // measured pixels by it gives the sparsification curve of docs/stereo.md.
  cv::Mat confidence;
  cv::Mat confident;  // CV_8UC1, 255 where measured and confidence >= confidence_threshold
  double confident_coverage = 0;  // share of pixels confident, 0..1
  double coverage = 0;            // share of pixels with a finite final disparity, 0..1
  double measured_coverage = 0;   // share of pixels measured, 0..1
  DisparityTiming timing;
};

inline constexpr uint16_t kNoSecondCost = 0xFFFF;

// The confidence of DisparityResult from its cost maps and valid mask (CV_32FC1 out). Exposed for
// tests and for callers that re-threshold.
void confidence_from_costs(const cv::Mat& best_cost, const cv::Mat& second_cost,
                           const cv::Mat& valid, cv::Mat& confidence);

// Computes disparity maps; owns its working buffers so that, after the first frame of a given
// size, compute() allocates nothing. Not thread-safe: one engine per thread of callers.
class DisparityEngine {
 public:
  explicit DisparityEngine(const DisparityOptions& options = {});
  ~DisparityEngine();
  DisparityEngine(DisparityEngine&&) noexcept;
  DisparityEngine& operator=(DisparityEngine&&) noexcept;

  // left, right: rectified 8-bit grey (or BGR, converted) of the same size. Throws Error on
  // mismatched or empty images and on a max_disparity not below the width. The returned reference
  // stays valid until the next compute().
  const DisparityResult& compute(const cv::Mat& left, const cv::Mat& right);

  const DisparityOptions& options() const { return options_; }

 private:
  struct Buffers;
  DisparityOptions options_;
  std::unique_ptr<Buffers> buffers_;
};

}  // namespace headloc
