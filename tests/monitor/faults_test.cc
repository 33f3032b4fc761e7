#include "headloc/monitor/faults.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

namespace headloc {
namespace {

constexpr std::int64_t kMs = 1000000;  // ns

bool has(const std::vector<Fault>& faults, FaultCode code) {
  return std::any_of(faults.begin(), faults.end(), [&](const Fault& f) { return f.code == code; });
}

// A textured image with sensor noise, different per seed.
cv::Mat scene(std::uint64_t seed) {
  cv::Mat img(120, 160, CV_8UC3);
  cv::randu(img, 40, 200);
  cv::Mat noise(img.size(), CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 2);
  return img;
}

struct Fixture {
  cv::Mat left = scene(1), right = scene(2);
  std::int64_t t = 1000 * kMs;
  FrameFaultDetector::Input input(const cv::Mat& l, const cv::Mat& r, std::int64_t skew = 0,
                                  std::int64_t age = 0) {
    t += 33 * kMs;
    return {&l, &r, t, t + skew, t + age};
  }
};

cv::Mat noisy(const cv::Mat& base, int seed) {
  cv::Mat noise(base.size(), CV_16SC3);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(noise, cv::RNG::NORMAL, 0, 3);
  cv::Mat out;
  cv::add(base, noise, out, cv::noArray(), CV_8UC3);
  return out;
}

TEST(FrameFaultDetector, AGoodPairHasNoFault) {
  FrameFaultDetector d;
  Fixture f;
  for (int i = 0; i < 30; ++i) {
    const cv::Mat l = noisy(f.left, i), r = noisy(f.right, 100 + i);
    const auto faults = d.check_frame(f.input(l, r, 2 * kMs, 5 * kMs));
    ASSERT_TRUE(faults.empty()) << faults[0];
  }
}

TEST(FrameFaultDetector, BlackAndSaturatedWithinOneFrame) {
  FrameFaultDetector d;
  Fixture f;
  const cv::Mat black = cv::Mat::zeros(f.left.size(), CV_8UC3);
  const cv::Mat white(f.left.size(), CV_8UC3, cv::Scalar::all(255));
  auto faults = d.check_frame(f.input(f.left, black));
  EXPECT_TRUE(has(faults, FaultCode::kRightBlack));
  EXPECT_FALSE(has(faults, FaultCode::kLeftBlack));
  EXPECT_NE(faults[0].detail.find("mean grey 0"), std::string::npos) << faults[0].detail;
  faults = d.check_frame(f.input(white, f.right));
  EXPECT_TRUE(has(faults, FaultCode::kLeftSaturated));
  // A covered lens with a little light is still black.
  const cv::Mat dim = noisy(cv::Mat(f.left.size(), CV_8UC3, cv::Scalar::all(4)), 7);
  EXPECT_TRUE(has(d.check_frame(f.input(dim, f.right)), FaultCode::kLeftBlack));
}

TEST(FrameFaultDetector, FrozenAfterTheConfiguredFramesAndClearsOnChange) {
  FaultOptions o;
  o.frozen_frames = 5;
  FrameFaultDetector d(o);
  Fixture f;
  for (int i = 0; i < 5; ++i)
    EXPECT_FALSE(has(d.check_frame(f.input(f.left, noisy(f.right, i))), FaultCode::kLeftFrozen))
        << i;
  auto faults = d.check_frame(f.input(f.left, noisy(f.right, 99)));
  EXPECT_TRUE(has(faults, FaultCode::kLeftFrozen));
  EXPECT_FALSE(has(faults, FaultCode::kRightFrozen));
  EXPECT_FALSE(
      has(d.check_frame(f.input(noisy(f.left, 1), noisy(f.right, 98))), FaultCode::kLeftFrozen));
}

TEST(FrameFaultDetector, SkewStaleAndMissingImages) {
  FrameFaultDetector d;
  Fixture f;
  EXPECT_TRUE(has(d.check_frame(f.input(f.left, f.right, 20 * kMs)), FaultCode::kSkew));
  EXPECT_FALSE(has(d.check_frame(f.input(f.left, f.right, 14 * kMs)), FaultCode::kSkew));
  EXPECT_TRUE(has(d.check_frame(f.input(f.left, f.right, 0, 300 * kMs)), FaultCode::kFrameStale));
  EXPECT_TRUE(has(d.check_frame({&f.left, nullptr, 0, 0, 0}), FaultCode::kCameraLost));
  const cv::Mat small(10, 10, CV_8UC3, cv::Scalar::all(100));
  EXPECT_TRUE(has(d.check_frame(f.input(f.left, small)), FaultCode::kBadFrame));
}

TEST(FrameFaultDetector, CoverageAndOverrun) {
  FrameFaultDetector d;
  EXPECT_TRUE(has(d.check_result(0.01, 10), FaultCode::kDisparityCollapsed));
  EXPECT_FALSE(has(d.check_result(0.5, 10), FaultCode::kDisparityCollapsed));
  EXPECT_FALSE(has(d.check_result(std::nullopt, 10), FaultCode::kDisparityCollapsed));
  EXPECT_TRUE(has(d.check_result(0.5, 150), FaultCode::kProcessingOverrun));
}

TEST(FaultOptions, ValidateNamesTheField) {
  FaultOptions o;
  o.saturated_fraction = 0;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("faults.saturated_fraction = 0"), std::string::npos)
        << e.what();
  }
}

TEST(FaultCodes, BitsAndNames) {
  EXPECT_EQ(fault_bits({{FaultCode::kLeftBlack, ""}, {FaultCode::kWatchdog, ""}}),
            static_cast<std::uint32_t>(FaultCode::kLeftBlack) |
                static_cast<std::uint32_t>(FaultCode::kWatchdog));
  EXPECT_EQ(to_string(FaultCode::kDisparityCollapsed), "disparity_collapsed");
  EXPECT_EQ(parse_safety_state("SLOW"), SafetyState::kSlow);
  EXPECT_EQ(parse_safety_state("slow"), std::nullopt);
}

}  // namespace
}  // namespace headloc
