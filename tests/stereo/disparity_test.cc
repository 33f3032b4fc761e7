// The disparity engine end to end: bad input, density, steady-state buffers, and accuracy on real
// Middlebury scenes against OpenCV's StereoBM measured in the same test.
#include <cmath>
#include <functional>
#include <string>
#include <utility>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/evaluation.h"
#include "headloc/stereo/interpolation.h"
#include "headloc/stereo/speckle.h"
#include "stereo_test_util.h"

namespace headloc {
namespace {

const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/";

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(DisparityOptions, ValidateNamesTheField) {
  DisparityOptions o;
  o.block = 8;
  EXPECT_NE(error_of([&] { o.validate(); }).find("block = 8"), std::string::npos);
  o = {};
  o.block = 17;
  EXPECT_NE(error_of([&] { o.validate(); }).find("block = 17"), std::string::npos);
  o = {};
  o.max_disparity = 0;
  EXPECT_NE(error_of([&] { o.validate(); }).find("max_disparity = 0"), std::string::npos);
  o = {};
  o.interest_k = 2;
  EXPECT_NE(error_of([&] { o.validate(); }).find("interest_k = 2"), std::string::npos);
  o = {};
  o.threads = 0;
  EXPECT_NE(error_of([&] { o.validate(); }).find("threads = 0"), std::string::npos);
  o = {};
  o.prefilter_shift = 5;
  EXPECT_NE(error_of([&] { o.validate(); }).find("prefilter_shift = 5"), std::string::npos);
  for (float sigma : {0.1f, 3.5f, -1.0f}) {
    o = {};
    o.presmooth_sigma = sigma;
    EXPECT_NE(error_of([&] { o.validate(); }).find("presmooth_sigma"), std::string::npos) << sigma;
  }
}

// The presmoothing blurs what is matched, and only that: the engine with presmooth_sigma gives
// the plain engine's result on the pair blurred beforehand, leaves the caller's images as they
// were, and on a noisy real pair measures more of it (the workcell preset's reason, docs/head.md).
TEST(DisparityEngine, PresmoothBlursOnlyWhatIsMatched) {
  cv::Mat left = load_image(kData + "cones/im2.png", ImageMode::kGray);
  cv::Mat right = load_image(kData + "cones/im6.png", ImageMode::kGray);
  cv::RNG rng(7);
  for (cv::Mat* m : {&left, &right}) {
    cv::Mat noise(m->size(), CV_16SC1);
    rng.fill(noise, cv::RNG::NORMAL, 0, 8);
    cv::Mat sum;
    cv::add(*m, noise, sum, cv::noArray(), CV_16SC1);
    sum.convertTo(*m, CV_8UC1);
  }
  const cv::Mat left_before = left.clone();
  DisparityOptions o;
  o.max_disparity = 64;
  o.prefilter_shift = 3;
  DisparityEngine plain(o);
  o.presmooth_sigma = 1.0f;
  DisparityEngine smoothed(o);
  const DisparityResult a = smoothed.compute(left, right);
  EXPECT_EQ(cv::countNonZero(left != left_before), 0);
  cv::Mat left_blurred, right_blurred;
  cv::GaussianBlur(left, left_blurred, {0, 0}, 1.0, 1.0, cv::BORDER_REPLICATE);
  cv::GaussianBlur(right, right_blurred, {0, 0}, 1.0, 1.0, cv::BORDER_REPLICATE);
  const DisparityResult b = plain.compute(left_blurred, right_blurred);
  EXPECT_EQ(cv::countNonZero(a.valid != b.valid), 0);
  EXPECT_EQ(cv::norm(a.measured, b.measured, cv::NORM_INF, a.valid), 0.0);
  const DisparityResult c = plain.compute(left, right);
  EXPECT_GT(a.measured_coverage, c.measured_coverage + 0.03)
      << a.measured_coverage << " vs " << c.measured_coverage;
}

// The divided x-derivative (the workcell pipeline's) measures a real pair about as well as
// StereoBM's undivided one, and is a different prefilter (a shift that did nothing would pass the
// first check too).
TEST(DisparityEngine, DividedPrefilterMeasuresARealPair) {
  const cv::Mat left = load_image(kData + "cones/im2.png");
  const cv::Mat right = load_image(kData + "cones/im6.png");
  DisparityOptions o;
  o.max_disparity = 64;
  o.prefilter_shift = 3;
  DisparityEngine divided(o);
  o.prefilter_shift = 0;
  DisparityEngine plain(o);
  const DisparityResult a = divided.compute(left, right);
  const DisparityResult b = plain.compute(left, right);
  EXPECT_GT(a.measured_coverage, 0.5 * b.measured_coverage);
  EXPECT_GT(cv::countNonZero(a.valid != b.valid), 1000);
}

TEST(DisparityEngine, RejectsBadInputWithClearMessages) {
  DisparityEngine engine(DisparityOptions{});
  const cv::Mat a(100, 120, CV_8UC1, cv::Scalar(10)), b(100, 121, CV_8UC1, cv::Scalar(10));
  EXPECT_NE(
      error_of([&] { engine.compute(a, b); }).find("left is 120x100 grey, right is 121x100 grey"),
      std::string::npos);
  EXPECT_NE(error_of([&] { engine.compute(cv::Mat(), a); }).find("empty"), std::string::npos);
  const cv::Mat c(100, 120, CV_8UC3, cv::Scalar(1, 2, 3));
  EXPECT_NE(error_of([&] { engine.compute(a, c); }).find("must match"), std::string::npos);
  DisparityOptions wide;
  wide.max_disparity = 200;
  DisparityEngine wide_engine(wide);
  EXPECT_NE(error_of([&] { wide_engine.compute(a, a); }).find("max_disparity = 200"),
            std::string::npos);
  const cv::Mat tiny(8, 8, CV_8UC1, cv::Scalar(0));
  DisparityOptions small;
  small.max_disparity = 4;
  DisparityEngine small_engine(small);
  EXPECT_NE(error_of([&] { small_engine.compute(tiny, tiny); }).find("larger than the window"),
            std::string::npos);
  const cv::Mat f(100, 120, CV_32FC1, cv::Scalar(0));
  EXPECT_NE(error_of([&] { engine.compute(f, f); }).find("8-bit"), std::string::npos);
}

TEST(DisparityEngine, IsDenseAndReusesBuffers) {
  const cv::Mat left = load_image(kData + "cones/im2.png");  // colour input is converted
  const cv::Mat right = load_image(kData + "cones/im6.png");
  DisparityOptions o;
  o.max_disparity = 64;
  DisparityEngine engine(o);
  const DisparityResult& first = engine.compute(left, right);
  const uchar* disparity_data = first.disparity.data;
  const uchar* measured_data = first.measured.data;
  EXPECT_DOUBLE_EQ(first.coverage, 1.0);
  EXPECT_GT(first.measured_coverage, 0.4);
  EXPECT_LT(first.measured_coverage, 1.0);
  // valid marks exactly the measured pixels.
  EXPECT_EQ(cv::countNonZero(first.valid),
            cv::countNonZero((first.measured == first.measured) &
                             (first.measured != static_cast<double>(kInvalidDisparity))));
  const DisparityResult& second = engine.compute(left, right);
  EXPECT_EQ(second.disparity.data, disparity_data);
  EXPECT_EQ(second.measured.data, measured_data);
  EXPECT_GT(second.timing.total_ms, 0.0);
}

TEST(Interpolation, FillsOcclusionsFromTheBackgroundAndSurfacesLinearly) {
  cv::Mat d(1, 10, CV_32FC1, cv::Scalar(static_cast<double>(kInvalidDisparity)));
  d.at<float>(0, 0) = 5;   // background
  d.at<float>(0, 4) = 20;  // foreground: the hole 1..3 is next to a 15 px jump
  d.at<float>(0, 5) = 20;
  d.at<float>(0, 9) = 21;  // 6..8 lies between 20 and 21: one surface
  cv::Mat filled;
  fill_disparity_holes(d, filled);
  for (int x = 1; x <= 3; ++x) EXPECT_FLOAT_EQ(filled.at<float>(0, x), 5.0f);
  EXPECT_FLOAT_EQ(filled.at<float>(0, 6), 20.25f);
  EXPECT_FLOAT_EQ(filled.at<float>(0, 8), 20.75f);
  cv::Mat rows(3, 4, CV_32FC1, cv::Scalar(static_cast<double>(kInvalidDisparity)));
  rows.at<float>(1, 2) = 7;  // rows 0 and 2 have no measurement: filled along columns
  fill_disparity_holes(rows, filled);
  EXPECT_EQ(cv::countNonZero(filled == 7), 12);
}

// The row-wise filling of empty rows equals the plain row-then-column reference bit for bit, on
// random maps with random holes, empty rows at the borders and inside, and jumps both ways.
TEST(Interpolation, AgreesWithTheTwoPassReferenceExactly) {
  cv::RNG rng(12);
  for (int trial = 0; trial < 40; ++trial) {
    const int h = rng.uniform(1, 40), w = rng.uniform(1, 50);
    cv::Mat d(h, w, CV_32FC1);
    rng.fill(d, cv::RNG::UNIFORM, 0.0, 30.0);
    const double hole_share = rng.uniform(0.0, 1.0);
    for (int y = 0; y < h; ++y) {
      const bool empty_row = rng.uniform(0.0, 1.0) < 0.3;
      for (int x = 0; x < w; ++x)
        if (empty_row || rng.uniform(0.0, 1.0) < hole_share) d.at<float>(y, x) = kInvalidDisparity;
    }
    cv::Mat fast, reference;
    fill_disparity_holes(d, fast);
    reference_fill_disparity_holes(d, reference);
    ASSERT_EQ(fast.size(), reference.size());
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const float a = fast.at<float>(y, x), b = reference.at<float>(y, x);
        ASSERT_TRUE(a == b || (std::isinf(a) && std::isinf(b)))
            << "trial " << trial << " (" << x << ", " << y << "): " << a << " vs " << b;
      }
  }
}

struct SceneRun {
  StereoScene scene;
  cv::Mat gt, bm;  // StereoBM (block 9) in the same run, +inf where it marks invalid
  DisparityResult ours;
};

SceneRun run_scene(const std::string& name) {
  for (const StereoScene& s : read_scene_list(kData)) {
    if (s.name != name) continue;
    const cv::Mat left = load_image(s.left, ImageMode::kGray);
    const cv::Mat right = load_image(s.right, ImageMode::kGray);
    DisparityOptions o;
    o.max_disparity = s.max_disparity;
    DisparityEngine engine(o);
    SceneRun run{s,
                 load_ground_truth(s.gt, s.gt_scale),
                 opencv_bm_disparity(left, right, s.max_disparity, 9),
                 {}};
    const DisparityResult& r = engine.compute(left, right);
    run.ours = r;  // shallow: the engine dies here, its buffers stay referenced
    return run;
  }
  ADD_FAILURE() << "scene " << name << " not in scenes.csv";
  return {};
}

// bad-1px shares of a and b over the known-GT pixels where mask is set and both are finite.
std::pair<double, double> bad1_on_common_pixels(const cv::Mat& a, const cv::Mat& b,
                                                const cv::Mat& mask, const cv::Mat& gt) {
  size_t n = 0, bad_a = 0, bad_b = 0;
  for (int y = 0; y < gt.rows; ++y)
    for (int x = 0; x < gt.cols; ++x) {
      const float g = gt.at<float>(y, x), p = a.at<float>(y, x), q = b.at<float>(y, x);
      if (!std::isfinite(g) || !std::isfinite(p) || !std::isfinite(q) || !mask.at<uint8_t>(y, x))
        continue;
      ++n;
      bad_a += std::abs(p - g) > 1 ? 1 : 0;
      bad_b += std::abs(q - g) > 1 ? 1 : 0;
    }
  EXPECT_GT(n, gt.total() / 4);
  return {static_cast<double>(bad_a) / static_cast<double>(n),
          static_cast<double>(bad_b) / static_cast<double>(n)};
}

// Our dense output (filled) against StereoBM with its holes counted as errors: a comparison that
// favours the dense method, so the two tests after it compare on the same pixels.
class BeatsStereoBM : public ::testing::TestWithParam<std::string> {};

TEST_P(BeatsStereoBM, OnDenseBadPixelRate) {
  const SceneRun run = run_scene(GetParam());
  const DisparityScore ours = score_disparity(run.ours.disparity, run.gt);
  const DisparityScore bm = score_disparity(run.bm, run.gt);
  EXPECT_DOUBLE_EQ(ours.coverage, 1.0);
  EXPECT_LT(ours.bad1, bm.bad1) << "headloc: " << ours << "\nStereoBM: " << bm;
}

// Where both measured, and where ours is also confident: the matchers are alike there (same
// window, same prefilter), so ours may be at most kSamePixelSlack worse (measured: within 0.1
// point on every scene, ours ahead on Motorcycle).
TEST_P(BeatsStereoBM, OnThePixelsBothMeasured) {
  constexpr double kSamePixelSlack = 0.002;  // bad-1px share
  const SceneRun run = run_scene(GetParam());
  const auto [ours, bm] = bad1_on_common_pixels(run.ours.measured, run.bm, run.ours.valid, run.gt);
  EXPECT_LE(ours, bm + kSamePixelSlack) << "measured by both: headloc " << ours << ", BM " << bm;
  const auto [ours_c, bm_c] =
      bad1_on_common_pixels(run.ours.measured, run.bm, run.ours.confident, run.gt);
  EXPECT_LE(ours_c, bm_c + kSamePixelSlack)
      << "confident and BM-valid: headloc " << ours_c << ", BM " << bm_c;
}

// The claim of docs/stereo.md: ranked by confidence, our most confident pixels making up StereoBM's
// coverage are at most as wrong as StereoBM's valid pixels.
TEST_P(BeatsStereoBM, AtStereoBMsCoverageIsAtMostAsWrong) {
  const SceneRun run = run_scene(GetParam());
  const DisparityScore bm = score_disparity(run.bm, run.gt);
  const ConfidenceRanking ranking(run.ours.measured, run.ours.confidence, run.gt);
  const SparsificationPoint ours = ranking.at_coverage(bm.coverage);
  ASSERT_TRUE(std::isfinite(ours.bad1)) << "headloc measured only " << ranking.measured_share();
  EXPECT_LE(ours.bad1, bm.bad1_measured) << "StereoBM: " << bm;
}

// The confident mask at the default threshold (chosen on Tsukuba, Cones and Reindeer as the lowest
// whose mask is at most as wrong as StereoBM's on each) sits at StereoBM's operating point or
// beyond: coverage at least kCoverageShare of StereoBM's and bad-1px at most kBadSlack above it.
// Measured: Tsukuba 88.0% / 4.79% against BM 88.4% / 4.96%; Wood2 60.5% / 1.43% against
// 56.5% / 1.42%; on Cones, Reindeer, Aloe and Motorcycle larger and less wrong.
TEST_P(BeatsStereoBM, ConfidentMaskAtStereoBMsOperatingPoint) {
  constexpr double kCoverageShare = 0.99, kBadSlack = 0.0005;
  const SceneRun run = run_scene(GetParam());
  const DisparityScore mask = score_disparity(run.ours.measured, run.ours.confident, run.gt);
  const DisparityScore bm = score_disparity(run.bm, run.gt);
  EXPECT_LE(mask.bad1_measured, bm.bad1_measured + kBadSlack)
      << "confident: " << mask << "\nBM: " << bm;
  EXPECT_GE(mask.coverage, kCoverageShare * bm.coverage) << "confident: " << mask << "\nBM: " << bm;
}

// Ranking by confidence sorts out errors: the most confident half of the measured pixels is far
// more often right than all of them.
TEST_P(BeatsStereoBM, ConfidenceRanksErrorsLast) {
  const SceneRun run = run_scene(GetParam());
  const ConfidenceRanking ranking(run.ours.measured, run.ours.confidence, run.gt);
  const double all = ranking.at_coverage(ranking.measured_share()).bad1;
  const double half = ranking.at_coverage(ranking.measured_share() / 2).bad1;
  EXPECT_LT(half, 0.6 * all) << "most confident half " << half << ", all measured " << all;
}

// Wood2, Aloe and Motorcycle were not used to choose the confidence threshold; Tsukuba, Cones and
// Reindeer were (ConfidentMaskAtLeastAsLargeAndAtMostAsWrong is an upper bound there).
INSTANTIATE_TEST_SUITE_P(Middlebury, BeatsStereoBM,
                         ::testing::Values("tsukuba", "cones", "reindeer", "wood2", "aloe",
                                           "motorcycle"));

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// Counts every cv::Mat allocation made while installed (OpenCV routes all Mat data through the
// default allocator).
class CountingAllocator : public cv::MatAllocator {
 public:
  explicit CountingAllocator(cv::MatAllocator* inner) : inner_(inner) {}
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    if (data == nullptr) ++count;
    return inner_->allocate(dims, sizes, type, data, step, flags, usage);
  }
  bool allocate(cv::UMatData* data, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return inner_->allocate(data, flags, usage);
  }
  void deallocate(cv::UMatData* data) const override { inner_->deallocate(data); }
  mutable int count = 0;

 private:
  cv::MatAllocator* inner_;
};

TEST(DisparityEngine, SteadyStateAllocatesNoImageMemory) {
  const cv::Mat left = load_image(kData + "cones/im2.png");
  const cv::Mat right = load_image(kData + "cones/im6.png");
  DisparityOptions o;
  o.max_disparity = 64;
  DisparityEngine engine(o);
  engine.compute(left, right);  // first frame of this size: buffers are sized
  cv::MatAllocator* standard = cv::Mat::getDefaultAllocator();
  CountingAllocator counting(standard);
  cv::Mat::setDefaultAllocator(&counting);
  engine.compute(left, right);
  engine.compute(left, right);
  const int during_compute = counting.count;
  const cv::Mat probe(10, 10, CV_8UC1);  // the counter does see allocations
  cv::Mat::setDefaultAllocator(standard);
  EXPECT_EQ(during_compute, 0);
  EXPECT_EQ(counting.count, 1);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The run-based speckle filter against OpenCV's filterSpeckles on real measured maps, over sizes
// and ranges: the same pixels survive.
TEST(SpeckleFilter, AgreesWithOpenCVsFilterSpecklesExactly) {
  for (const char* scene : {"cones", "wood2"}) {
    const StereoScene* found = nullptr;
    const std::vector<StereoScene> scenes = read_scene_list(kData);
    for (const StereoScene& s : scenes)
      if (s.name == scene) found = &s;
    ASSERT_NE(found, nullptr);
    DisparityOptions o;
    o.max_disparity = found->max_disparity;
    o.speckle_size = 0;
    DisparityEngine engine(o);
    const cv::Mat raw = engine
                            .compute(load_image(found->left, ImageMode::kGray),
                                     load_image(found->right, ImageMode::kGray))
                            .measured.clone();
    SpeckleFilter filter;
    for (const int size : {1, 50, 400})
      for (const float range : {0.5f, 1.0f, 2.0f}) {
        cv::Mat ours = raw.clone(), reference = raw.clone();
        filter.apply(ours, size, range);
        reference_filter_speckles(reference, size, range);
        const int removed = cv::countNonZero(raw != reference);
        EXPECT_EQ(cv::countNonZero(ours != reference), 0)
            << scene << " size " << size << " range " << range;
        if (size >= 50) {
          EXPECT_GT(removed, 100) << "the case must remove something";
        }
      }
  }
}

// The same on random maps of small and odd widths (the vectorised rows' tails, runs touching the
// borders, single columns), with a range that links many neighbours and one that links few.
TEST(SpeckleFilter, AgreesWithOpenCVsFilterSpecklesOnRandomMaps) {
  cv::RNG rng(7);
  SpeckleFilter filter;  // reused across sizes, as the engine does
  for (int trial = 0; trial < 60; ++trial) {
    const int h = rng.uniform(1, 30), w = rng.uniform(1, 70);
    const cv::Mat d = stereo_test::random_disparity_with_holes(rng, h, w, 6.0);
    const int size = rng.uniform(1, 40);
    const float range = trial % 2 == 0 ? 1.0f : 3.0f;
    cv::Mat ours = d.clone(), reference = d.clone();
    filter.apply(ours, size, range);
    reference_filter_speckles(reference, size, range);
    ASSERT_EQ(cv::countNonZero(ours != reference), 0)
        << "trial " << trial << ": " << w << "x" << h << " size " << size << " range " << range;
  }
}

}  // namespace
}  // namespace headloc
