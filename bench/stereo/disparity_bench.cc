// The whole disparity pipeline (SAD + interest operator + left-right check + interpolation +
// sub-pixel) against OpenCV's StereoBM (block 9, left-right check and speckle filter on) and
// StereoSGBM, on a 640x480 crop of a real Middlebury pair, with 64 and 128 disparities, on the same
// threads (OpenCV's pool and ours both use every core).
//
//   build/bin/disparity_bench --benchmark_min_time=1
// Report the ratios headloc / StereoBM of the same run.
#include <benchmark/benchmark.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>

#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/evaluation.h"

namespace {

struct Pair {
  cv::Mat left, right;
};

// A 640x480 crop of Middlebury 2014 "Motorcycle" (quarter size, 741x500).
const Pair& pair() {
  static const Pair p = [] {
    const std::string dir = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/motorcycle/";
    const cv::Rect roi(101, 20, 640, 480);
    return Pair{
        headloc::load_image(dir + "motorcycle_left.png", headloc::ImageMode::kGray)(roi).clone(),
        headloc::load_image(dir + "motorcycle_right.png", headloc::ImageMode::kGray)(roi).clone()};
  }();
  return p;
}

void run_headloc(benchmark::State& state, int prefilter_shift) {
  headloc::DisparityOptions o;
  o.max_disparity = static_cast<int>(state.range(0));
  o.block = 9;
  o.prefilter_shift = prefilter_shift;
  o.threads = static_cast<int>(state.range(1));
  cv::setNumThreads(o.threads);
  headloc::DisparityEngine engine(o);
  double sad_ms = 0, rest_ms = 0;
  for (auto _ : state) {
    const headloc::DisparityResult& res = engine.compute(pair().left, pair().right);
    benchmark::DoNotOptimize(res.disparity.data);
    sad_ms += res.timing.cost_ms;
    rest_ms += res.timing.total_ms - res.timing.cost_ms;
  }
  // Wall time per frame of the SAD kernel with its checks, and of everything else.
  const double n = static_cast<double>(state.iterations());
  state.counters["sad_ms"] = sad_ms / n;
  state.counters["rest_ms"] = rest_ms / n;
  state.SetLabel("dense, 100% coverage");
}

// The library's default (prefilter_shift 0, StereoBM's prefilter).
void BM_Headloc(benchmark::State& state) { run_headloc(state, 0); }
// The configuration the monitor and `headloc locate` run (LocatePipelineOptions::
// workcell_defaults(): prefilter_shift 3); issue 12 item 6 asks for at most 0.5x StereoBM here.
void BM_HeadlocMonitor(benchmark::State& state) { run_headloc(state, 3); }

void BM_StereoBM(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  cv::setNumThreads(static_cast<int>(state.range(1)));
  cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(n, 9);
  bm->setDisp12MaxDiff(1);
  bm->setSpeckleWindowSize(100);
  bm->setSpeckleRange(32);
  cv::Mat d16;
  for (auto _ : state) {
    bm->compute(pair().left, pair().right, d16);
    benchmark::DoNotOptimize(d16.data);
  }
  state.SetLabel("sparse, fixed-point");
}

void BM_StereoSGBM(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  cv::setNumThreads(static_cast<int>(state.range(1)));
  cv::Ptr<cv::StereoSGBM> sgbm = cv::StereoSGBM::create(0, n, 5, 8 * 25, 32 * 25, 1, 63, 10, 100,
                                                        32, cv::StereoSGBM::MODE_SGBM);
  cv::Mat d16;
  for (auto _ : state) {
    sgbm->compute(pair().left, pair().right, d16);
    benchmark::DoNotOptimize(d16.data);
  }
}

// Arguments: disparities, threads. One thread compares the work per core (robust on a loaded
// machine); two threads is the product's configuration on a two-core box.
#define HEADLOC_DISPARITY_ARGS \
  ArgNames({"N", "threads"})->Args({64, 1})->Args({128, 1})->Args({64, 2})->Args({128, 2})
BENCHMARK(BM_Headloc)->HEADLOC_DISPARITY_ARGS->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_HeadlocMonitor)->HEADLOC_DISPARITY_ARGS->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StereoBM)->HEADLOC_DISPARITY_ARGS->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StereoSGBM)->HEADLOC_DISPARITY_ARGS->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
