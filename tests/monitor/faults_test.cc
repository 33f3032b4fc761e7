#include "headloc/monitor/faults.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <limits>
#include <random>

#include <opencv2/imgproc.hpp>

#include "headloc/monitor/monitor.h"
#include "test_cell.h"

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

// A truncated JPEG that a lenient decoder lets through: OpenCV over libjpeg-turbo repeats the last
// decoded row down to the bottom. The repeated rows are a frame_corrupt fault on that side.
TEST(FrameFaultDetector, RepeatedBottomRowsAreACorruptFrame) {
  FrameFaultDetector d;
  Fixture f;
  EXPECT_FALSE(
      has(d.check_frame(f.input(noisy(f.left, 1), noisy(f.right, 2))), FaultCode::kFrameCorrupt));
  EXPECT_EQ(d.left_stats().repeated_bottom_rows, 0);
  cv::Mat cut = noisy(f.left, 3);
  const int first = cut.rows * 3 / 10;  // cut to 30%: the rows below repeat the last good one
  for (int r = first + 1; r < cut.rows; ++r) cut.row(first).copyTo(cut.row(r));
  const auto faults = d.check_frame(f.input(cut, noisy(f.right, 4)));
  ASSERT_TRUE(has(faults, FaultCode::kFrameCorrupt));
  EXPECT_EQ(d.left_stats().repeated_bottom_rows, cut.rows - 1 - first);
  EXPECT_NE(faults.back().detail.find("left image: the bottom 83 of 120 rows repeat"),
            std::string::npos)
      << faults.back().detail;
  // A flat fill repeats too; a few repeated rows (below 5% of the height) do not count.
  cv::Mat flat = noisy(f.right, 5);
  flat.rowRange(60, 120).setTo(cv::Scalar::all(128));
  EXPECT_TRUE(has(d.check_frame(f.input(noisy(f.left, 6), flat)), FaultCode::kFrameCorrupt));
  cv::Mat few = noisy(f.right, 7);
  for (int r = 115; r < 120; ++r) few.row(114).copyTo(few.row(r));  // 5 rows: 4.2%
  EXPECT_FALSE(has(d.check_frame(f.input(noisy(f.left, 8), few)), FaultCode::kFrameCorrupt));
  FaultOptions off;
  off.repeated_rows_share = 0;
  FrameFaultDetector no_check(off);
  EXPECT_FALSE(
      has(no_check.check_frame(f.input(cut, noisy(f.right, 9))), FaultCode::kFrameCorrupt));
}

// The coverage fault looked at the whole frame only: a frame whose bottom 70% has no disparity
// (the grey rest of a truncated JPEG) still had 30% coverage, far above the 2% limit.
TEST(FrameFaultDetector, ABandWithoutDisparityIsCollapsedWhateverTheWholeFrameSays) {
  FrameFaultDetector d;
  cv::Mat valid(480, 640, CV_8U, cv::Scalar(255));
  valid.rowRange(144, 480).setTo(0);
  const double whole = static_cast<double>(cv::countNonZero(valid)) / 640.0 / 480.0;
  EXPECT_FALSE(has(d.check_result(whole, 10), FaultCode::kDisparityCollapsed));  // 30% > 2%
  const std::vector<double> bands = disparity_band_coverage(valid, 8);
  ASSERT_EQ(bands.size(), 8u);
  EXPECT_DOUBLE_EQ(bands[0], 1.0);
  EXPECT_DOUBLE_EQ(bands[7], 0.0);
  const auto faults = d.check_bands(bands, valid.rows);
  ASSERT_TRUE(has(faults, FaultCode::kDisparityCollapsed));
  EXPECT_NE(faults[0].detail.find("below 0.5% in 5 of 8 image bands (worst: rows 180-239, 0%)"),
            std::string::npos)
      << faults[0].detail;
  // A textureless band (a plain wall: 2% measured, as the bottom of Middlebury's wood2) is fine.
  cv::Mat wall(480, 640, CV_8U, cv::Scalar(255));
  wall.rowRange(420, 480).setTo(0);
  wall.rowRange(420, 480).colRange(0, 13).setTo(255);  // 13 / 640 = 2%
  EXPECT_TRUE(d.check_bands(disparity_band_coverage(wall, 8), 480).empty());
  // The same on a float disparity (a pipeline without a mask): +inf and 0 are invalid.
  cv::Mat disp(480, 640, CV_32F, cv::Scalar(12.0f));
  disp.rowRange(144, 480).setTo(std::numeric_limits<float>::infinity());
  EXPECT_TRUE(
      has(d.check_bands(disparity_band_coverage(disp, 8, 4), 480), FaultCode::kDisparityCollapsed));
  EXPECT_TRUE(disparity_band_coverage(cv::Mat(), 8).empty());
  FaultOptions off;
  off.min_band_coverage = 0;
  EXPECT_TRUE(FrameFaultDetector(off).check_bands(bands, 480).empty());
}

// Through Monitor::step: a pair the source marks as damaged is FAULT (frame_corrupt) at once,
// whatever the pipeline made of it; a band without disparity is FAULT too.
TEST(Monitor, ADamagedFrameOrABlindBandIsFault) {
  MonitorConfig c = testing_cell::one_zone_config();
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  c.faults.frame_deadline_ms = 5000;  // the largest allowed: no frame here is late
  c.faults.watchdog_ms = 5000;
  Monitor monitor(c, testing_cell::test_rig(), std::nullopt);
  Fixture f;
  StereoFrame frame;
  cv::resize(noisy(f.left, 1), frame.left, {64, 48});
  cv::resize(noisy(f.right, 2), frame.right, {64, 48});
  frame.t_left_ns = frame.t_right_ns = steady_now_ns();
  PerceptionResult p;
  p.disparity = cv::Mat(48, 64, CV_32F, cv::Scalar(6.0f));
  MonitorStep s = monitor.step(frame, &p, "", steady_now_ns(), 1.0);
  ASSERT_TRUE(s.faults.empty()) << s.faults[0];
  EXPECT_EQ(s.state, SafetyState::kClear);
  frame.damage = "left camera /dev/video0: frame 7 flagged as damaged by the driver";
  s = monitor.step(frame, &p, "", steady_now_ns(), 2.0);
  EXPECT_EQ(s.state, SafetyState::kFault);
  ASSERT_EQ(s.faults.size(), 1u);
  EXPECT_EQ(s.faults[0].code, FaultCode::kFrameCorrupt);
  EXPECT_EQ(s.faults[0].detail, frame.damage);
  frame.damage.clear();
  EXPECT_EQ(monitor.step(frame, &p, "", steady_now_ns(), 3.0).state, SafetyState::kClear);
  p.disparity_valid = cv::Mat(48, 64, CV_8U, cv::Scalar(255));
  p.disparity_valid.rowRange(30, 48).setTo(0);  // the bottom 3/8 measured nothing
  s = monitor.step(frame, &p, "", steady_now_ns(), 4.0);
  EXPECT_EQ(s.state, SafetyState::kFault);
  EXPECT_TRUE(has(s.faults, FaultCode::kDisparityCollapsed));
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
  for (const auto& [set, field] :
       std::vector<std::pair<std::function<void(FaultOptions&)>, std::string>>{
           {[](FaultOptions& b) { b.coverage_bands = 0; }, "faults.coverage_bands = 0"},
           {[](FaultOptions& b) { b.min_band_coverage = 1; }, "faults.min_band_coverage = 1"},
           {[](FaultOptions& b) { b.repeated_rows_share = 2; },
            "faults.repeated_rows_share = 2"}}) {
    FaultOptions b;
    set(b);
    try {
      b.validate();
      ADD_FAILURE() << field;
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  }
}

TEST(FaultCodes, BitsAndNames) {
  EXPECT_EQ(fault_bits({{FaultCode::kLeftBlack, ""}, {FaultCode::kWatchdog, ""}}),
            static_cast<std::uint32_t>(FaultCode::kLeftBlack) |
                static_cast<std::uint32_t>(FaultCode::kWatchdog));
  EXPECT_EQ(to_string(FaultCode::kDisparityCollapsed), "disparity_collapsed");
  EXPECT_EQ(to_string(FaultCode::kFrameCorrupt), "frame_corrupt");
  EXPECT_EQ(static_cast<std::uint32_t>(FaultCode::kFrameCorrupt), 1u << 14);
  EXPECT_EQ(parse_safety_state("SLOW"), SafetyState::kSlow);
  EXPECT_EQ(parse_safety_state("slow"), std::nullopt);
}

}  // namespace
}  // namespace headloc
