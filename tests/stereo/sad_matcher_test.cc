// The optimised SAD kernels against the plain reference: exact agreement on real image crops, for
// every variant this processor runs, over blocks, disparity ranges and refinement switches.
#include <cstdlib>
#include <string>
#include <tuple>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/interest.h"
#include "headloc/stereo/sad_reference.h"
#include "stereo_test_util.h"

namespace headloc {
namespace {

const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/";

struct Crop {
  cv::Mat left, right;
};

// A 97x61 crop of Cones: odd sizes exercise the chunk tails.
const Crop& cones_crop() {
  static const Crop c = [] {
    const cv::Rect roi(170, 150, 97, 61);
    return Crop{load_image(kData + "cones/im2.png", ImageMode::kGray)(roi).clone(),
                load_image(kData + "cones/im6.png", ImageMode::kGray)(roi).clone()};
  }();
  return c;
}

// Counts pixels where a and b differ (both +inf counts as equal).
int count_differences(const cv::Mat& a, const cv::Mat& b) {
  int n = 0;
  for (int y = 0; y < a.rows; ++y)
    for (int x = 0; x < a.cols; ++x) {
      const float p = a.at<float>(y, x), q = b.at<float>(y, x);
      if (!(p == q)) ++n;
    }
  return n;
}

using stereo_test::ScopedSimd;

using Params = std::tuple<const char*, int, int, bool, float, float>;  // simd, block, N, lr, u, t

class SadAgreesWithReference : public ::testing::TestWithParam<Params> {};

// The engine's options for a kernel test: the kernel sees exactly the images the reference sees
// (no prefilter), and its output is compared before any post-processing.
DisparityOptions kernel_options(const Params& params) {
  const auto [simd, block, n, lr, uniqueness, threshold] = params;
  DisparityOptions o;
  o.block = block;
  o.max_disparity = n;
  o.left_right_check = lr;
  o.uniqueness = uniqueness;
  o.interest_threshold = threshold;
  o.interpolate = false;
  o.prefilter = Prefilter::kNone;
  o.speckle_size = 0;
  o.threads = 2;
  return o;
}

TEST_P(SadAgreesWithReference, Exactly) {
  const auto [simd, block, n, lr, uniqueness, threshold] = GetParam();
  if (!stereo_test::cpu_runs(simd)) GTEST_SKIP() << simd << " does not run on this processor";
  ScopedSimd scoped(simd);
  const DisparityOptions o = kernel_options(GetParam());
  DisparityEngine engine(o);
  const Crop& c = cones_crop();
  const DisparityResult& result = engine.compute(c.left, c.right);
  const cv::Mat measured = result.measured.clone();
  cv::Mat interest;
  if (threshold > 0) interest_mask(c.left, {o.interest_k, threshold, block}, interest);
  const ReferenceSad reference = reference_sad(c.left, c.right, interest, o);
  EXPECT_EQ(count_differences(measured, reference.disparity), 0);
  // The cost maps behind the confidence, at every pixel with a window, exactly.
  EXPECT_EQ(cv::countNonZero(result.best_cost != reference.best_cost), 0);
  EXPECT_EQ(cv::countNonZero(result.second_cost != reference.second_cost), 0);
  EXPECT_GT(cv::countNonZero(reference.second_cost), static_cast<int>(measured.total() / 2));
  // The test is only meaningful if pixels were measured (with uniqueness 0.1 and the interest
  // threshold, 14-16% of these crops are; inf == inf made the old check count every pixel).
  EXPECT_GT(cv::countNonZero(measured != static_cast<double>(kInvalidDisparity)),
            measured.total() / 10);
}

INSTANTIATE_TEST_SUITE_P(
    Variants, SadAgreesWithReference,
    ::testing::Values(
        Params{"generic", 9, 32, true, 0.0f, 0.0f}, Params{"avx2", 9, 32, true, 0.0f, 0.0f},
        Params{"avx2", 3, 16, true, 0.0f, 0.0f}, Params{"avx2", 5, 48, false, 0.0f, 0.0f},
        Params{"avx2", 15, 40, true, 0.0f, 0.0f}, Params{"avx2", 11, 64, true, 0.0f, 0.0f},
        Params{"avx2", 9, 33, true, 0.1f, 0.0f}, Params{"generic", 7, 20, true, 0.1f, 3.0f},
        Params{"avx2", 7, 20, true, 0.0f, 3.0f}, Params{"avx2", 13, 7, true, 0.0f, 0.0f},
        Params{"avx512", 9, 32, true, 0.0f, 0.0f}, Params{"avx512", 3, 16, true, 0.0f, 0.0f},
        Params{"avx512", 5, 48, false, 0.0f, 0.0f}, Params{"avx512", 15, 40, true, 0.0f, 0.0f},
        Params{"avx512", 11, 64, true, 0.0f, 0.0f}, Params{"avx512", 9, 64, true, 0.1f, 0.0f},
        Params{"avx512", 9, 33, true, 0.1f, 0.0f}, Params{"avx512", 9, 96, true, 0.0f, 0.0f},
        Params{"avx512", 5, 80, true, 0.0f, 0.0f}, Params{"avx512", 7, 20, true, 0.0f, 3.0f},
        Params{"avx512", 13, 7, true, 0.0f, 0.0f}));

// The vector kernels update the right winners two pixels at a time, with a lone pixel where a
// run of columns has an odd count: the 97-wide crop has one at the end of each row, this 96-wide
// one none (with block 9: 88 columns, all in pairs; with 64 disparities the pair that crosses
// into the columns without masked lanes).
TEST(SadAgreesWithReferenceEvenWidth, Exactly) {
  const Crop& c = cones_crop();
  const cv::Mat left = c.left(cv::Rect(0, 0, 96, c.left.rows)).clone();
  const cv::Mat right = c.right(cv::Rect(0, 0, 96, c.right.rows)).clone();
  if (!stereo_test::cpu_runs("avx2")) GTEST_SKIP() << "avx2 does not run on this processor";
  for (const char* simd : {"avx2", "avx512"}) {
    if (!stereo_test::cpu_runs(simd)) continue;  // avx512 where the processor has it
    for (const int n : {20, 64}) {
      ScopedSimd scoped(simd);
      const DisparityOptions o = kernel_options(Params{simd, 9, n, true, 0.1f, 0.0f});
      DisparityEngine engine(o);
      const DisparityResult& result = engine.compute(left, right);
      const ReferenceSad reference = reference_sad(left, right, cv::Mat(), o);
      EXPECT_EQ(count_differences(result.measured, reference.disparity), 0) << simd << " " << n;
      EXPECT_EQ(cv::countNonZero(result.best_cost != reference.best_cost), 0) << simd << " " << n;
      EXPECT_EQ(cv::countNonZero(result.second_cost != reference.second_cost), 0)
          << simd << " " << n;
      EXPECT_GT(cv::countNonZero(result.measured != static_cast<double>(kInvalidDisparity)),
                result.measured.total() / 10)
          << simd << " " << n;
    }
  }
}

// The same on the crop with every grey level halved (0..127): the vector kernels then slide
// their column sums with byte differences (the x-Sobel prefilter's range with cap <= 63, what the
// monitor runs), a path of its own; with one pixel of 255 in the right image they do not.
class SadAgreesWithReferenceNarrow : public ::testing::TestWithParam<Params> {};

TEST_P(SadAgreesWithReferenceNarrow, Exactly) {
  const auto [simd, block, n, lr, uniqueness, threshold] = GetParam();
  if (!stereo_test::cpu_runs(simd)) GTEST_SKIP() << simd << " does not run on this processor";
  ScopedSimd scoped(simd);
  const DisparityOptions o = kernel_options(GetParam());
  const Crop& c = cones_crop();
  for (const bool one_bright_pixel : {false, true}) {
    cv::Mat left = c.left / 2, right = c.right / 2;
    double high = 0;
    cv::minMaxLoc(right, nullptr, &high);
    ASSERT_LE(high, 127.0);
    if (one_bright_pixel) right.at<uint8_t>(right.rows / 2, right.cols / 3) = 255;
    DisparityEngine engine(o);
    const DisparityResult& result = engine.compute(left, right);
    cv::Mat interest;
    if (threshold > 0) interest_mask(left, {o.interest_k, threshold, block}, interest);
    const ReferenceSad reference = reference_sad(left, right, interest, o);
    EXPECT_EQ(count_differences(result.measured, reference.disparity), 0) << one_bright_pixel;
    EXPECT_EQ(cv::countNonZero(result.best_cost != reference.best_cost), 0) << one_bright_pixel;
    EXPECT_EQ(cv::countNonZero(result.second_cost != reference.second_cost), 0) << one_bright_pixel;
    EXPECT_GT(cv::countNonZero(result.measured != static_cast<double>(kInvalidDisparity)),
              result.measured.total() / 10);
  }
}

// Disparity ranges that are and are not multiples of the lanes (16 / 32 per vector), blocks
// whose window reaches the crop's odd borders.
INSTANTIATE_TEST_SUITE_P(Variants, SadAgreesWithReferenceNarrow,
                         ::testing::Values(Params{"generic", 9, 32, true, 0.0f, 0.0f},
                                           Params{"avx2", 9, 64, true, 0.0f, 0.0f},
                                           Params{"avx2", 5, 33, true, 0.1f, 0.0f},
                                           Params{"avx2", 15, 20, false, 0.0f, 3.0f},
                                           Params{"avx2", 3, 80, true, 0.0f, 0.0f},
                                           Params{"avx512", 9, 64, true, 0.0f, 0.0f},
                                           Params{"avx512", 5, 33, true, 0.1f, 0.0f},
                                           Params{"avx512", 15, 20, false, 0.0f, 3.0f},
                                           Params{"avx512", 3, 80, true, 0.0f, 0.0f}));

TEST(Confidence, IsTheCostMarginOfMeasuredPixels) {
  const cv::Mat best = (cv::Mat_<uint16_t>(1, 5) << 100, 100, 0, 50, 10);
  const cv::Mat second = (cv::Mat_<uint16_t>(1, 5) << 199, 100, 9, kNoSecondCost, 10);
  const cv::Mat valid = (cv::Mat_<uint8_t>(1, 5) << 255, 255, 255, 255, 0);
  cv::Mat confidence;
  confidence_from_costs(best, second, valid, confidence);
  EXPECT_FLOAT_EQ(confidence.at<float>(0, 0), 99.0f / 200.0f);
  EXPECT_FLOAT_EQ(confidence.at<float>(0, 1), 0.0f);  // a tie: no margin
  EXPECT_FLOAT_EQ(confidence.at<float>(0, 2), 0.9f);  // 9 / 10
  EXPECT_FLOAT_EQ(confidence.at<float>(0, 3), 0.0f);  // no rival disparity searched
  EXPECT_FLOAT_EQ(confidence.at<float>(0, 4), 0.0f);  // not measured
}

TEST(SadMatcher, RecoversAKnownShiftOfARealImage) {
  // The right image is the left shifted by 7 px: every measured pixel away from the left border
  // must find d = 7 exactly.
  constexpr int kShift = 7;
  const cv::Mat left =
      load_image(kData + "cones/im2.png", ImageMode::kGray)(cv::Rect(0, 0, 200, 120)).clone();
  cv::Mat right(left.size(), CV_8UC1, cv::Scalar(0));
  left.colRange(kShift, left.cols).copyTo(right.colRange(0, left.cols - kShift));
  DisparityOptions o;
  o.max_disparity = 16;
  o.interpolate = false;
  o.subpixel = false;
  DisparityEngine engine(o);
  const DisparityResult& r = engine.compute(left, right);
  int checked = 0;
  for (int y = 0; y < left.rows; ++y)
    for (int x = 30; x < left.cols - 30; ++x) {
      const float d = r.measured.at<float>(y, x);
      if (std::isfinite(d)) {
        EXPECT_EQ(d, kShift) << "at " << x << "," << y;
        ++checked;
      }
    }
  EXPECT_GT(checked, 3000);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The per-frame interest operator (integer sums) against the plain float version.
TEST(InterestOperator, AgreesWithThePlainVersion) {
  const cv::Mat gray = load_image(kData + "tsukuba/im3.png", ImageMode::kGray);
  for (const InterestOptions o :
       {InterestOptions{1, 1.0f, 9}, InterestOptions{1, 3.5f, 5}, InterestOptions{1, 0.5f, 9},
        InterestOptions{1, 2.0f, 15}, InterestOptions{1, 6.0f, 3}, InterestOptions{1, 2.5f, 1},
        InterestOptions{3, 2.0f, 9}, InterestOptions{9, 1.0f, 3}}) {
    cv::Mat plain, fast;
    interest_mask(gray, o, plain);
    InterestOperator op(o);
    op.compute(gray, fast);
    const int rejected = cv::countNonZero(plain == 0);
    EXPECT_GT(rejected, 100) << "k " << o.k << " t " << o.threshold;
    EXPECT_EQ(cv::countNonZero(plain != fast), 0) << "k " << o.k << " t " << o.threshold;
  }
}

// Images shorter and narrower than the window: every border rule at once.
TEST(InterestOperator, AgreesOnImagesSmallerThanTheWindow) {
  const cv::Mat gray = load_image(kData + "tsukuba/im3.png", ImageMode::kGray);
  for (const cv::Size size : {cv::Size(20, 6), cv::Size(7, 30), cv::Size(3, 3), cv::Size(40, 12)})
    for (const float t : {0.5f, 2.0f, 8.0f}) {
      const cv::Mat crop = gray(cv::Rect(cv::Point(150, 120), size)).clone();
      const InterestOptions o{1, t, 9};
      cv::Mat plain, fast;
      interest_mask(crop, o, plain);
      InterestOperator op(o);
      op.compute(crop, fast);
      EXPECT_EQ(cv::countNonZero(plain != fast), 0) << size << " t " << t;
    }
}

// An empty image gives an empty mask (the row kernels are not run on zero columns).
TEST(InterestOperator, AnEmptyImageGivesAnEmptyMask) {
  for (const int k : {1, 3}) {
    InterestOperator op(InterestOptions{k, 2.0f, 9});
    cv::Mat mask(4, 4, CV_8UC1, cv::Scalar(7));
    op.compute(cv::Mat(), mask);
    EXPECT_TRUE(mask.empty()) << "k " << k;
  }
}

// Wider than 128 disparities: the kernel's general (non-specialised) path.
TEST(SadMatcher, ManyDisparitiesAgreeWithReference) {
  const cv::Rect roi(20, 100, 400, 31);
  const cv::Mat l = load_image(kData + "aloe/aloeL.jpg", ImageMode::kGray)(roi).clone();
  const cv::Mat r = load_image(kData + "aloe/aloeR.jpg", ImageMode::kGray)(roi).clone();
  DisparityOptions o;
  o.max_disparity = 170;
  o.block = 7;
  o.interest_threshold = 0;
  o.prefilter = Prefilter::kNone;
  o.speckle_size = 0;
  o.interpolate = false;
  DisparityEngine engine(o);
  const cv::Mat measured = engine.compute(l, r).measured;
  EXPECT_EQ(count_differences(measured, reference_sad_disparity(l, r, cv::Mat(), o)), 0);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// Sub-pixel refinement: a real image shifted by 6.5 px (mean of the 6 and 7 px integer shifts, so
// no resampling filter is involved) is measured near 6.5, not in integer steps.
TEST(SadMatcher, SubPixelRefinementSplitsTheStep) {
  const cv::Mat base =
      load_image(kData + "cones/im2.png", ImageMode::kGray)(cv::Rect(0, 0, 240, 120)).clone();
  cv::Mat right(base.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < base.rows; ++y)
    for (int x = 0; x + 7 < base.cols; ++x)
      right.at<uint8_t>(y, x) =
          static_cast<uint8_t>((base.at<uint8_t>(y, x + 6) + base.at<uint8_t>(y, x + 7) + 1) / 2);
  DisparityOptions o;
  o.max_disparity = 16;
  o.interpolate = false;
  double err_sub = 0, err_int = 0;
  int n = 0;
  for (const bool subpixel : {true, false}) {
    o.subpixel = subpixel;
    DisparityEngine engine(o);
    const cv::Mat m = engine.compute(base, right).measured;
    for (int y = 10; y < base.rows - 10; ++y)
      for (int x = 30; x < base.cols - 30; ++x) {
        const float d = m.at<float>(y, x);
        if (!std::isfinite(d)) continue;
        (subpixel ? err_sub : err_int) += std::abs(static_cast<double>(d) - 6.5);
        n += subpixel ? 1 : 0;
      }
  }
  ASSERT_GT(n, 2000);
  EXPECT_LT(err_sub / n, 0.25);  // integer disparities are off by 0.5 px by construction
  EXPECT_LT(err_sub, 0.6 * err_int);
}

// A quarter-pixel shift: the equiangular (V) fit of SAD costs halves the bias a parabola through
// the same costs has there (pixel locking: estimates pulled towards the whole pixel).
TEST(SadMatcher, SubPixelQuarterShiftIsUnbiased) {
  const cv::Mat base =
      load_image(kData + "cones/im2.png", ImageMode::kGray)(cv::Rect(0, 0, 240, 120)).clone();
  cv::Mat right(base.size(), CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < base.rows; ++y)
    for (int x = 0; x + 7 < base.cols; ++x)
      right.at<uint8_t>(y, x) = static_cast<uint8_t>(
          std::lround(0.75 * base.at<uint8_t>(y, x + 6) + 0.25 * base.at<uint8_t>(y, x + 7)));
  DisparityOptions o;
  o.max_disparity = 16;
  o.interpolate = false;
  const cv::Mat m = DisparityEngine(o).compute(base, right).measured;
  double sum = 0;
  int n = 0;
  for (int y = 10; y < base.rows - 10; ++y)
    for (int x = 30; x < base.cols - 30; ++x) {
      const float d = m.at<float>(y, x);
      if (!std::isfinite(d)) continue;
      sum += static_cast<double>(d);
      ++n;
    }
  ASSERT_GT(n, 2000);
  const double mean = sum / n;
  // Measured: 6.187 with the V fit, 6.120 with the parabola (pixel locking towards 6).
  EXPECT_NEAR(mean, 6.25, 0.1) << "mean disparity " << mean;
}

}  // namespace
}  // namespace headloc
