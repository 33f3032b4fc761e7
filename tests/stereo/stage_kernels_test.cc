// The disparity stage's row kernels outside SAD (lib/stereo/src/stage_kernels.h) with AVX2
// against their plain loops (HEADLOC_SIMD=generic): the interest mask, the speckle filter and every
// output of the engine byte for byte, on random images of odd and small widths (the vector steps'
// tails and the border columns), and the interest mask and speckle filter against their
// independent references (interest_mask's float version, OpenCV's filterSpeckles).
#include <cstdlib>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/stereo/disparity.h"
#include "headloc/stereo/interest.h"
#include "headloc/stereo/speckle.h"
#include "stereo_test_util.h"

namespace headloc {
namespace {

using stereo_test::ScopedSimd;

// Bytes that differ between two images of the same size and type (+inf == +inf).
int differing_bytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return -1;
  int n = 0;
  for (int y = 0; y < a.rows; ++y) {
    const uint8_t* p = a.ptr<uint8_t>(y);
    const uint8_t* q = b.ptr<uint8_t>(y);
    for (size_t i = 0; i < a.cols * a.elemSize(); ++i) n += p[i] != q[i] ? 1 : 0;
  }
  return n;
}

// Smooth blobs plus noise: textured and flat parts, so the interest mask and the checks both keep
// and reject pixels. The right image is the left shifted by `shift` px with its own noise.
void random_pair(cv::RNG& rng, cv::Size size, int shift, cv::Mat& left, cv::Mat& right) {
  cv::Mat base(size.height, size.width + shift, CV_8UC1);
  rng.fill(base, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(base, base, cv::Size(0, 0), rng.uniform(0.5, 3.0));
  cv::Mat flat = base(cv::Rect(0, 0, base.cols, base.rows / 3));
  flat.setTo(rng.uniform(0, 256));
  left = base(cv::Rect(shift, 0, size.width, size.height)).clone();
  right = base(cv::Rect(0, 0, size.width, size.height)).clone();
  cv::Mat noise(size, CV_8UC1);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 4);
  right += noise;
}

TEST(StageKernels, InterestMaskAgreesWithThePlainLoopsAndTheFloatVersion) {
  cv::RNG rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    const cv::Size size(rng.uniform(1, 90), rng.uniform(1, 40));
    cv::Mat left, right;
    random_pair(rng, size, 0, left, right);
    const InterestOptions o{1, static_cast<float>(rng.uniform(0.2, 6.0)),
                            2 * rng.uniform(0, 8) + 1};
    cv::Mat plain, vector, reference;
    {
      const ScopedSimd generic("generic");
      InterestOperator(o).compute(left, plain);
    }
    InterestOperator(o).compute(left, vector);
    interest_mask(left, o, reference);
    ASSERT_EQ(differing_bytes(vector, plain), 0) << size << " window " << o.window;
    ASSERT_EQ(differing_bytes(vector, reference), 0) << size << " window " << o.window;
  }
}

// The fused speckle row (AVX2) and the plain loops against filterSpeckles on maps wider than one
// vector step, with tails of every length.
TEST(StageKernels, SpeckleFilterAgreesWithOpenCVBothWays) {
  cv::RNG rng(5);
  SpeckleFilter filter;              // the default kernel (AVX2 where the processor has it)
  SpeckleFilter plain_filter = [] {  // the plain loops: the choice is made when it is made
    const ScopedSimd generic("generic");
    return SpeckleFilter();
  }();
  for (int trial = 0; trial < 60; ++trial) {
    const int h = rng.uniform(1, 25), w = rng.uniform(1, 120);
    const cv::Mat d =
        stereo_test::random_disparity_with_holes(rng, h, w, trial % 3 == 0 ? 200.0 : 6.0);
    const int size = rng.uniform(1, 40);
    const float range = trial % 2 == 0 ? 1.0f : 3.0f;
    cv::Mat plain = d.clone(), vector = d.clone(), reference = d.clone();
    plain_filter.apply(plain, size, range);
    filter.apply(vector, size, range);
    reference_filter_speckles(reference, size, range);
    ASSERT_EQ(differing_bytes(plain, reference), 0) << "trial " << trial;
    ASSERT_EQ(differing_bytes(vector, reference), 0) << "trial " << trial;
  }
}

// Every output of the engine, the kernels of stage_kernels.h with AVX2 against the plain loops
// (the SAD kernel is then the generic one too: it agrees with the others exactly,
// sad_matcher_test).
TEST(StageKernels, EngineOutputsAreByteIdenticalToThePlainLoops) {
  if (!stereo_test::cpu_runs("avx2")) GTEST_SKIP() << "avx2 does not run on this processor";
  cv::RNG rng(3);
  int measured_trials = 0;
  for (int trial = 0; trial < 16; ++trial) {
    const cv::Size size(rng.uniform(24, 110), rng.uniform(16, 40));
    cv::Mat left, right;
    random_pair(rng, size, rng.uniform(0, 8), left, right);
    DisparityOptions o;
    o.block = 2 * rng.uniform(1, 5) + 1;
    o.max_disparity = rng.uniform(1, std::min(20, size.width - o.block));
    o.prefilter = trial % 4 == 3 ? Prefilter::kNone : Prefilter::kXSobel;
    o.prefilter_shift = rng.uniform(0, 4);
    o.interest_threshold = trial % 5 == 4 ? 0.0f : static_cast<float>(rng.uniform(0.2, 3.0));
    o.speckle_size = rng.uniform(0, 30);
    o.interpolate = trial % 3 != 2;
    o.threads = 1 + trial % 2;
    o.confidence_threshold = static_cast<float>(rng.uniform(0.0, 0.3));
    DisparityResult plain;
    {
      const ScopedSimd generic("generic");
      DisparityEngine engine(o);
      const DisparityResult& r = engine.compute(left, right);
      plain = r;
      for (cv::Mat* m : {&plain.disparity, &plain.measured, &plain.valid, &plain.confidence,
                         &plain.confident, &plain.best_cost, &plain.second_cost})
        *m = m->clone();
    }
    DisparityEngine engine(o);
    const DisparityResult& vector = engine.compute(left, right);
    const std::string what = "trial " + std::to_string(trial);
    measured_trials += vector.measured_coverage > 0.1 ? 1 : 0;
    EXPECT_EQ(differing_bytes(vector.disparity, plain.disparity), 0) << what;
    EXPECT_EQ(differing_bytes(vector.measured, plain.measured), 0) << what;
    EXPECT_EQ(differing_bytes(vector.valid, plain.valid), 0) << what;
    EXPECT_EQ(differing_bytes(vector.confidence, plain.confidence), 0) << what;
    EXPECT_EQ(differing_bytes(vector.confident, plain.confident), 0) << what;
    EXPECT_EQ(differing_bytes(vector.best_cost, plain.best_cost), 0) << what;
    EXPECT_EQ(differing_bytes(vector.second_cost, plain.second_cost), 0) << what;
    EXPECT_EQ(vector.measured_coverage, plain.measured_coverage) << what;
    EXPECT_EQ(vector.confident_coverage, plain.confident_coverage) << what;
    EXPECT_EQ(vector.coverage, plain.coverage) << what;
  }
  EXPECT_GE(measured_trials, 12) << "most pairs must have measured pixels to compare";
}

// The masks and counts against their definitions (cv::compare, cv::countNonZero), which the
// engine used before the fused passes.
TEST(StageKernels, MasksAndCountsMatchTheirDefinitions) {
  cv::RNG rng(8);
  cv::Mat left, right;
  random_pair(rng, cv::Size(101, 37), 5, left, right);
  DisparityOptions o;
  o.max_disparity = 16;
  o.block = 5;
  for (const char* simd : {"generic", "default"}) {
    const ScopedSimd scoped(simd);
    DisparityEngine engine(o);
    const DisparityResult& r = engine.compute(left, right);
    cv::Mat valid, confident;
    cv::compare(r.measured, static_cast<double>(kInvalidDisparity), valid, cv::CMP_NE);
    EXPECT_EQ(differing_bytes(r.valid, valid), 0) << simd;
    cv::Mat confidence;
    confidence_from_costs(r.best_cost, r.second_cost, r.valid, confidence);
    EXPECT_EQ(differing_bytes(r.confidence, confidence), 0) << simd;
    cv::compare(confidence, static_cast<double>(o.confidence_threshold), confident, cv::CMP_GE);
    cv::bitwise_and(confident, valid, confident);
    EXPECT_EQ(differing_bytes(r.confident, confident), 0) << simd;
    const double total = static_cast<double>(valid.total());
    EXPECT_EQ(r.measured_coverage, cv::countNonZero(valid) / total) << simd;
    EXPECT_EQ(r.confident_coverage, cv::countNonZero(confident) / total) << simd;
    EXPECT_GT(cv::countNonZero(valid), 100) << simd;
    EXPECT_GT(cv::countNonZero(valid != confident), 0) << simd << ": the threshold must matter";
  }
}

}  // namespace
}  // namespace headloc
