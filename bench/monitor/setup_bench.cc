// The setup page's cost on the processing thread (headloc-monitor --setup; apps/headloc-monitor/
// setup.h, docs/monitor.md): per frame a clock reading while throttled; at most 10 times a second
// the step's JSON for the page; at most 5 times a second a copy of the image and the disparity
// (640x480). The peer: OpenCV copying the same two images.
#include <benchmark/benchmark.h>

#include <chrono>

#include <opencv2/core.hpp>

#include "setup.h"

namespace headloc {
namespace {

const cv::Size kImage(640, 480);

MonitorStep two_people() {
  MonitorStep step;
  step.state = SafetyState::kSlow;
  step.frame = "0042";
  PersonStatus head;
  head.track_id = 3;
  head.p_left = {0.2, -0.4, 3.1};
  head.box = cv::Rect(300, 120, 60, 70);
  head.distance_m = 1.4;
  PersonStatus body = head;
  body.track_id = 0;
  body.from_head = false;
  for (int i = 0; i < 60; ++i) body.footprint_left.emplace_back(0.01 * i, 0.9, 3.2);  // its cells
  step.people = {head, body};
  step.nearest_m = 1.4;
  return step;
}

void setup_step_throttled(benchmark::State& state) {
  SetupState setup;  // the default intervals: images 0.2 s, steps 0.1 s
  const MonitorStep step = two_people();
  setup.set_step(step);
  for (auto _ : state) setup.set_step(step);
}
BENCHMARK(setup_step_throttled)->Unit(benchmark::kNanosecond)->UseRealTime();

void setup_step_json(benchmark::State& state) {
  SetupState setup(std::chrono::milliseconds(0));
  const MonitorStep step = two_people();
  for (auto _ : state) setup.set_step(step);
}
BENCHMARK(setup_step_json)->Unit(benchmark::kMicrosecond)->UseRealTime();

void setup_offer_images(benchmark::State& state) {
  SetupState setup(std::chrono::milliseconds(0));
  cv::Mat left(kImage, CV_8UC3), disparity(kImage, CV_32F);
  cv::randu(left, 0, 255);
  cv::randu(disparity, 0.0, 64.0);
  for (auto _ : state) setup.offer_images(left, disparity);
}
BENCHMARK(setup_offer_images)->Unit(benchmark::kMicrosecond)->UseRealTime();

void opencv_copy_peer(benchmark::State& state) {
  cv::Mat left(kImage, CV_8UC3), disparity(kImage, CV_32F);
  cv::randu(left, 0, 255);
  cv::randu(disparity, 0.0, 64.0);
  for (auto _ : state) {
    cv::Mat a = left.clone(), b = disparity.clone();
    benchmark::DoNotOptimize(a.data);
    benchmark::DoNotOptimize(b.data);
  }
}
BENCHMARK(opencv_copy_peer)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace headloc

BENCHMARK_MAIN();
