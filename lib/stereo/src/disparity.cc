#include "headloc/stereo/disparity.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"
#include "headloc/stereo/interest.h"
#include "headloc/stereo/interpolation.h"
#include "headloc/stereo/speckle.h"
#include "sad_kernel.h"
#include "simd_clones.h"
#include "stage_kernels.h"

namespace headloc {
namespace {

// The share of pixels other than +inf.
double measured_share(const cv::Mat& disparity, const detail::StageKernels& kernels) {
  size_t measured = 0;
  for (int y = 0; y < disparity.rows; ++y)
    measured +=
        static_cast<size_t>(kernels.measured_count(disparity.ptr<float>(y), disparity.cols));
  return static_cast<double>(measured) / static_cast<double>(disparity.total());
}

// clamp(Sobel_x, -cap, cap) + cap as 8-bit, borders replicated (StereoBM's x-Sobel prefilter), a
// row at a time (stage_kernels.h). An earlier version divided by 8 first (Sobel's gain on a ramp);
// that quantises weak texture away: on the pixels both call measured, its bad-1px was 4.4% against
// StereoBM's 3.4% on Cones, 3.6% without the division.
void x_sobel(const cv::Mat& gray, int cap, int shift, const detail::StageKernels& kernels,
             cv::Mat& out) {
  const int w = gray.cols, h = gray.rows;
  out.create(gray.size(), CV_8UC1);
  for (int y = 0; y < h; ++y)
    kernels.x_sobel_row(gray.ptr<uint8_t>(std::max(y - 1, 0)), gray.ptr<uint8_t>(y),
                        gray.ptr<uint8_t>(std::min(y + 1, h - 1)), w, cap, shift,
                        out.ptr<uint8_t>(y));
}

}  // namespace

HEADLOC_AVX2_CLONES void confidence_from_costs(const cv::Mat& best_cost, const cv::Mat& second_cost,
                                               const cv::Mat& valid, cv::Mat& confidence) {
  CV_Assert(best_cost.type() == CV_16UC1 && second_cost.type() == CV_16UC1 &&
            valid.type() == CV_8UC1 && best_cost.size() == second_cost.size() &&
            best_cost.size() == valid.size());
  confidence.create(best_cost.size(), CV_32FC1);
  for (int y = 0; y < best_cost.rows; ++y) {
    const uint16_t* __restrict c1 = best_cost.ptr<uint16_t>(y);
    const uint16_t* __restrict c2 = second_cost.ptr<uint16_t>(y);
    const uint8_t* __restrict v = valid.ptr<uint8_t>(y);
    float* __restrict out = confidence.ptr<float>(y);
    int x = 0;
#if defined(__SSE2__)
    // 8 pixels a step with SSE2 intrinsics: the same float operations as the plain loop below,
    // and the select without a branch (GCC left the plain select on the narrow types scalar).
    const __m128i zero = _mm_setzero_si128(),
                  none = _mm_set1_epi16(static_cast<short>(kNoSecondCost));
    const __m128 one = _mm_set1_ps(1.0f);
    for (; x + 8 <= best_cost.cols; x += 8) {
      const __m128i a16 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(c1 + x));
      const __m128i b16 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(c2 + x));
      const __m128i v8 = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(v + x));
      // 0xFFFF in 16-bit lanes where the pixel keeps its margin.
      const __m128i keep16 =
          _mm_andnot_si128(_mm_or_si128(_mm_cmpeq_epi16(_mm_unpacklo_epi8(v8, zero), zero),
                                        _mm_cmpeq_epi16(b16, none)),
                           _mm_set1_epi16(-1));
      for (int half = 0; half < 2; ++half) {
        const __m128i a32 =
            half == 0 ? _mm_unpacklo_epi16(a16, zero) : _mm_unpackhi_epi16(a16, zero);
        const __m128i b32 =
            half == 0 ? _mm_unpacklo_epi16(b16, zero) : _mm_unpackhi_epi16(b16, zero);
        const __m128i k32 =
            half == 0 ? _mm_unpacklo_epi16(keep16, keep16) : _mm_unpackhi_epi16(keep16, keep16);
        const __m128 a = _mm_cvtepi32_ps(a32), b = _mm_cvtepi32_ps(b32);
        const __m128 margin = _mm_div_ps(_mm_sub_ps(b, a), _mm_add_ps(b, one));
        _mm_storeu_ps(out + x + 4 * half, _mm_and_ps(margin, _mm_castsi128_ps(k32)));
      }
    }
#endif
    for (; x < best_cost.cols; ++x) {
      const float a = static_cast<float>(c1[x]), b = static_cast<float>(c2[x]);
      out[x] = v[x] != 0 && c2[x] != kNoSecondCost ? (b - a) / (b + 1.0f) : 0.0f;
    }
  }
}

void DisparityOptions::validate() const {
  require_option(max_disparity >= 1 && max_disparity <= 1024, "max_disparity",
                 std::to_string(max_disparity), "1..1024");
  require_option(block >= 3 && block <= 15 && block % 2 == 1, "block", std::to_string(block),
                 "an odd window side in 3..15 (16-bit costs hold B^2 * 255 for B <= 15)");
  require_option(interest_k == 1 || interest_k == 3 || interest_k == 9 || interest_k == 27,
                 "interest_k", std::to_string(interest_k), "a power of 3: 1, 3, 9 or 27");
  require_option(interest_threshold >= 0, "interest_threshold", std::to_string(interest_threshold),
                 ">= 0 grey levels (0 disables the interest operator)");
  require_option(left_right_tolerance >= 0, "left_right_tolerance",
                 std::to_string(left_right_tolerance), ">= 0 pixels");
  require_option(uniqueness >= 0 && uniqueness <= 1, "uniqueness", std::to_string(uniqueness),
                 "0..1");
  require_option(prefilter_shift >= 0 && prefilter_shift <= 4, "prefilter_shift",
                 std::to_string(prefilter_shift), "0..4");
  require_option(prefilter_cap >= 1 && prefilter_cap <= 127, "prefilter_cap",
                 std::to_string(prefilter_cap), "1..127");
  require_option(presmooth_sigma == 0 || (presmooth_sigma >= 0.3f && presmooth_sigma <= 3),
                 "presmooth_sigma", std::to_string(presmooth_sigma), "0 (off) or 0.3..3 pixels");
  require_option(speckle_size >= 0, "speckle_size", std::to_string(speckle_size), ">= 0 pixels");
  require_option(speckle_range > 0, "speckle_range", std::to_string(speckle_range), "> 0 pixels");
  require_option(threads >= 1 && threads <= 64, "threads", std::to_string(threads), "1..64");
  require_option(confidence_threshold >= 0 && confidence_threshold < 1, "confidence_threshold",
                 std::to_string(confidence_threshold), "0..1 (0 keeps every measured pixel)");
}

namespace {

// Throws for a pair the engine cannot match with these options.
void check_pair(const cv::Mat& left, const cv::Mat& right, const DisparityOptions& o) {
  require_same_shape(left, right, "disparity");
  if (left.depth() != CV_8U)
    throw Error("disparity: images must be 8-bit grey or BGR, got " + describe(left));
  if (o.max_disparity >= left.cols)
    throw OptionError("max_disparity = " + std::to_string(o.max_disparity) +
                      ": expected less than the image width " + std::to_string(left.cols));
  if (left.cols < o.block + 1 || left.rows < o.block + 1)
    throw OptionError("block = " + std::to_string(o.block) + ": the image (" + describe(left) +
                      ") must be larger than the window");
}

// The image itself when it is grey, else its grey conversion in `buffer`.
const cv::Mat& grey_of(const cv::Mat& image, cv::Mat& buffer) {
  if (image.channels() == 1) return image;
  cv::cvtColor(image, buffer, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return buffer;
}

// grey itself without presmoothing (sigma 0), else its Gaussian blur in `buffer`.
const cv::Mat& presmoothed(const cv::Mat& grey, float sigma, cv::Mat& buffer) {
  if (sigma <= 0) return grey;
  const double s = static_cast<double>(sigma);
  cv::GaussianBlur(grey, buffer, {0, 0}, s, s, cv::BORDER_REPLICATE);
  return buffer;
}

// Runs job(0) .. job(jobs - 1), side by side on OpenCV's pool when threads > 1; each job writes
// its own buffers.
template <typename Job>
void run_jobs(int threads, int jobs, const Job& job) {
  if (threads == 1) {
    for (int i = 0; i < jobs; ++i) job(i);
    return;
  }
  cv::parallel_for_(
      cv::Range(0, jobs),
      [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) job(i);
      },
      std::min(jobs, threads));
}

}  // namespace

// The engine's buffers, reused from frame to frame, and the steps of compute() that fill them.
struct DisparityEngine::Buffers {
  cv::Mat left_gray, right_gray, left_smooth, right_smooth, interest, left_filtered, right_filtered;
  std::optional<InterestOperator> interest_operator;
  SpeckleFilter speckle;
  std::vector<detail::SadScratch> scratch;
  detail::SadBandFn band = nullptr;
  const detail::StageKernels* kernels = nullptr;  // the other row kernels (stage_kernels.h)
  DisparityResult result;

  // The interest mask of the left image and, side by side, the x-Sobel prefilter of both.
  void interest_and_prefilter(const cv::Mat& left, const cv::Mat& right, const DisparityOptions& o);
  // SAD with the checks and the sub-pixel step (stereo-color-face-localization.txt eq. 6), in
  // bands of rows side by side: result.measured and the costs; rows without a window are invalid.
  void match(const cv::Mat& left, const cv::Mat& right, const DisparityOptions& o);
  // The speckle filter, then the mask of the measured pixels and their share.
  void refine(const DisparityOptions& o);
  // Side by side: the confidence from the costs with its mask, and the holes filled.
  void confidence_and_fill(const DisparityOptions& o);
};

void DisparityEngine::Buffers::interest_and_prefilter(const cv::Mat& left, const cv::Mat& right,
                                                      const DisparityOptions& o) {
  run_jobs(o.threads, 2, [&](int i) {
    if (i == 0) {
      if (interest_operator) {
        interest_operator->compute(left, interest);
      } else {
        interest.release();
      }
    } else if (o.prefilter == Prefilter::kXSobel) {
      x_sobel(left, o.prefilter_cap, o.prefilter_shift, *kernels, left_filtered);
      x_sobel(right, o.prefilter_cap, o.prefilter_shift, *kernels, right_filtered);
    }
  });
}

void DisparityEngine::Buffers::match(const cv::Mat& left, const cv::Mat& right,
                                     const DisparityOptions& o) {
  DisparityResult& res = result;
  const int r = o.block / 2;
  res.measured.create(left.size(), CV_32FC1);
  res.measured.rowRange(0, r).setTo(static_cast<double>(kInvalidDisparity));
  res.measured.rowRange(left.rows - r, left.rows).setTo(static_cast<double>(kInvalidDisparity));
  for (cv::Mat* m : {&res.best_cost, &res.second_cost}) {
    m->create(left.size(), CV_16UC1);
    m->rowRange(0, r).setTo(0);
    m->rowRange(left.rows - r, left.rows).setTo(0);
  }
  const detail::SadParams params{
      o.max_disparity, r,          o.left_right_check ? o.left_right_tolerance : -1.0f,
      o.uniqueness,    o.subpixel, true};
  const detail::SadOutput output{&res.measured, &res.best_cost, &res.second_cost};
  const int rows = left.rows - 2 * r;
  const int bands = std::min(o.threads, std::max(1, rows / (4 * o.block)));
  const auto run_band = [&](int i) {
    const int y0 = r + rows * i / bands, y1 = r + rows * (i + 1) / bands;
    band(left, right, interest, params, y0, y1, scratch[static_cast<size_t>(i)], output);
  };
  if (bands == 1) {
    run_band(0);
  } else {
    cv::parallel_for_(
        cv::Range(0, bands),
        [&](const cv::Range& range) {
          for (int i = range.start; i < range.end; ++i) run_band(i);
        },
        bands);
  }
}

void DisparityEngine::Buffers::refine(const DisparityOptions& o) {
  DisparityResult& res = result;
  if (o.speckle_size > 0) speckle.apply(res.measured, o.speckle_size, o.speckle_range);
  // The mask and its count in one pass (cv::compare against +inf and cv::countNonZero).
  res.valid.create(res.measured.size(), CV_8UC1);
  size_t measured = 0;
  for (int y = 0; y < res.measured.rows; ++y)
    measured += static_cast<size_t>(kernels->valid_row(
        res.measured.ptr<float>(y), res.measured.cols, res.valid.ptr<uint8_t>(y)));
  res.measured_coverage = static_cast<double>(measured) / static_cast<double>(res.valid.total());
}

void DisparityEngine::Buffers::confidence_and_fill(const DisparityOptions& o) {
  DisparityResult& res = result;
  // Both only read the measured map and the mask.
  run_jobs(o.threads, 2, [&](int i) {
    Stopwatch job_watch;
    if (i == 0) {
      // confidence_from_costs, the confident mask (confidence >= threshold, and measured) and its
      // count in one pass.
      res.confidence.create(res.best_cost.size(), CV_32FC1);
      res.confident.create(res.best_cost.size(), CV_8UC1);
      size_t confident = 0;
      for (int y = 0; y < res.best_cost.rows; ++y)
        confident += static_cast<size_t>(kernels->confidence_row(
            res.best_cost.ptr<uint16_t>(y), res.second_cost.ptr<uint16_t>(y),
            res.valid.ptr<uint8_t>(y), res.best_cost.cols, o.confidence_threshold,
            res.confidence.ptr<float>(y), res.confident.ptr<uint8_t>(y)));
      res.confident_coverage =
          static_cast<double>(confident) / static_cast<double>(res.valid.total());
      res.timing.confidence_ms = job_watch.elapsed_ms();
    } else {
      if (o.interpolate) {
        fill_disparity_holes(res.measured, res.disparity);
        res.coverage = measured_share(res.disparity, *kernels);
      } else {
        res.measured.copyTo(res.disparity);
        res.coverage = res.measured_coverage;
      }
      res.timing.interpolate_ms = job_watch.elapsed_ms();
    }
  });
}

DisparityEngine::DisparityEngine(const DisparityOptions& options)
    : options_(options), buffers_(std::make_unique<Buffers>()) {
  options_.validate();
  buffers_->band = detail::select_sad_band();
  buffers_->kernels = &detail::select_stage_kernels();
  buffers_->scratch.resize(static_cast<size_t>(options_.threads));
  if (options_.interest_threshold > 0)
    buffers_->interest_operator.emplace(
        InterestOptions{options_.interest_k, options_.interest_threshold, options_.block});
}

DisparityEngine::~DisparityEngine() = default;
DisparityEngine::DisparityEngine(DisparityEngine&&) noexcept = default;
DisparityEngine& DisparityEngine::operator=(DisparityEngine&&) noexcept = default;

const DisparityResult& DisparityEngine::compute(const cv::Mat& left, const cv::Mat& right) {
  Stopwatch total;
  const DisparityOptions& o = options_;
  check_pair(left, right, o);
  Buffers& b = *buffers_;
  DisparityResult& res = b.result;
  res.timing = {};

  const cv::Mat& left_in = grey_of(left, b.left_gray);
  const cv::Mat& right_in = grey_of(right, b.right_gray);
  Stopwatch watch;
  const cv::Mat& left_grey = presmoothed(left_in, o.presmooth_sigma, b.left_smooth);
  const cv::Mat& right_grey = presmoothed(right_in, o.presmooth_sigma, b.right_smooth);
  b.interest_and_prefilter(left_grey, right_grey, o);
  const bool prefilter = o.prefilter == Prefilter::kXSobel;
  res.timing.interest_ms = watch.elapsed_ms();

  watch.restart();
  b.match(prefilter ? b.left_filtered : left_grey, prefilter ? b.right_filtered : right_grey, o);
  res.timing.cost_ms = watch.elapsed_ms();

  watch.restart();
  b.refine(o);
  res.timing.refine_ms = watch.elapsed_ms();

  b.confidence_and_fill(o);
  res.timing.total_ms = total.elapsed_ms();
  return res;
}

}  // namespace headloc
