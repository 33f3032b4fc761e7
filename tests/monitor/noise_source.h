// A camera-like test source for the run loop's tests: `frames` pairs of seeded noise (64x48 BGR),
// one every `period`, named by their sequence number, then `at_end` (kEnd, kLost with a V4L2-like
// message, or kTimeout from then on).
#pragma once

#include <chrono>
#include <cstdint>
#include <limits>
#include <string>
#include <thread>

#include <opencv2/core.hpp>

#include "headloc/io/frame_source.h"

namespace headloc::testing_sources {

inline cv::Mat noise_image(std::uint64_t seed) {
  cv::Mat m(48, 64, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 30, 220);
  return m;
}

class NoiseSource : public FrameSource {
 public:
  static constexpr int kEndless = std::numeric_limits<int>::max();
  NoiseSource(int frames, std::chrono::milliseconds period, ReadStatus at_end = ReadStatus::kEnd)
      : frames_(frames), period_(period), at_end_(at_end) {}
  FrameRead read(std::chrono::milliseconds) override {
    FrameRead r;
    if (stats_.delivered >= static_cast<std::uint64_t>(frames_)) {
      if (at_end_ == ReadStatus::kTimeout)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      r.status = at_end_;
      r.message = "left camera /dev/video0: capture failed (VIDIOC_DQBUF): No such device";
      return r;
    }
    std::this_thread::sleep_for(period_);
    r.status = ReadStatus::kFrame;
    r.frame.left = noise_image(2 * stats_.delivered);
    r.frame.right = noise_image(2 * stats_.delivered + 1);
    r.frame.t_left_ns = r.frame.t_right_ns = steady_now_ns();
    r.frame.name = std::to_string(stats_.delivered);
    r.frame.sequence = stats_.delivered++;
    return r;
  }
  SourceStats stats() const override { return stats_; }
  std::string describe() const override { return "noise test source"; }

 private:
  int frames_;
  std::chrono::milliseconds period_;
  ReadStatus at_end_;
  SourceStats stats_;
};

}  // namespace headloc::testing_sources
