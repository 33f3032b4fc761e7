// The disparity engine end to end: bad input, density, steady-state buffers, and accuracy on real
// Middlebury scenes against OpenCV's StereoBM measured in the same test.
#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/evaluation.h"
#include "headloc/stereo/interpolation.h"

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
  EXPECT_EQ(cv::countNonZero(first.valid), cv::countNonZero((first.measured == first.measured) &
                                                            (first.measured != kInvalidDisparity)));
  const DisparityResult& second = engine.compute(left, right);
  EXPECT_EQ(second.disparity.data, disparity_data);
  EXPECT_EQ(second.measured.data, measured_data);
  EXPECT_GT(second.timing.total_ms, 0.0);
}

TEST(Interpolation, FillsOcclusionsFromTheBackgroundAndSurfacesLinearly) {
  cv::Mat d(1, 10, CV_32FC1, cv::Scalar(kInvalidDisparity));
  d.at<float>(0, 0) = 5;   // background
  d.at<float>(0, 4) = 20;  // foreground: the hole 1..3 is next to a 15 px jump
  d.at<float>(0, 5) = 20;
  d.at<float>(0, 9) = 21;  // 6..8 lies between 20 and 21: one surface
  cv::Mat filled;
  fill_disparity_holes(d, filled);
  for (int x = 1; x <= 3; ++x) EXPECT_FLOAT_EQ(filled.at<float>(0, x), 5.0f);
  EXPECT_FLOAT_EQ(filled.at<float>(0, 6), 20.25f);
  EXPECT_FLOAT_EQ(filled.at<float>(0, 8), 20.75f);
  cv::Mat rows(3, 4, CV_32FC1, cv::Scalar(kInvalidDisparity));
  rows.at<float>(1, 2) = 7;  // rows 0 and 2 have no measurement: filled along columns
  fill_disparity_holes(rows, filled);
  EXPECT_EQ(cv::countNonZero(filled == 7), 12);
}

// Dense bad-1px (invalid counted as bad) must be below StereoBM's on real scenes.
class BeatsStereoBM : public ::testing::TestWithParam<std::string> {};

TEST_P(BeatsStereoBM, OnDenseBadPixelRate) {
  for (const StereoScene& s : read_scene_list(kData)) {
    if (s.name != GetParam()) continue;
    const cv::Mat left = load_image(s.left, ImageMode::kGray);
    const cv::Mat right = load_image(s.right, ImageMode::kGray);
    const cv::Mat gt = load_ground_truth(s.gt, s.gt_scale);
    DisparityOptions o;
    o.max_disparity = s.max_disparity;
    DisparityEngine engine(o);
    const DisparityScore ours = score_disparity(engine.compute(left, right).disparity, gt);
    const DisparityScore bm =
        score_disparity(opencv_bm_disparity(left, right, s.max_disparity, 9), gt);
    EXPECT_DOUBLE_EQ(ours.coverage, 1.0);
    EXPECT_LT(ours.bad1, bm.bad1) << "headloc: " << ours << "\nStereoBM: " << bm;
    return;
  }
  FAIL() << "scene " << GetParam() << " not in scenes.csv";
}

INSTANTIATE_TEST_SUITE_P(Middlebury, BeatsStereoBM,
                         ::testing::Values("tsukuba", "cones", "reindeer", "wood2", "motorcycle"));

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
