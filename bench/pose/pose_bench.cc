// Pose per head: features from a rendered view's disparity and the regressor of the shipped model
// (models/pose_default.yml.gz), at 1 and 3 m; the OpenCV peer is cv::HOGDescriptor on the same
// head window (the classic OpenCV window descriptor), in the same run. The network regressor's
// forward pass alone (BM_PoseNetForward, and its plain reference) has its own peer: the same
// weights run by OpenCV's dnn module (BM_OpenCV_DnnForward), both on one thread.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/dnn.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "headloc/head/locate_pipeline.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/pose/pose_registration.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace {

using namespace headloc;
const std::filesystem::path kRoot(HEADLOC_SOURCE_DIR);

struct Frame {
  PoseView view;
  cv::Mat disparity, measured;
};

const Frame& frame(double depth_m) {
  static std::map<double, std::unique_ptr<Frame>> cache;
  auto& f = cache[depth_m];
  if (!f) {
    static const HeadLibrary heads = load_head_library(kRoot / "data/heads");
    static const SyntheticTextures tex = load_workcell_textures(kRoot / "data/faces");
    PoseSceneOptions o;
    o.min_depth_m = o.max_depth_m = depth_m;
    f = std::make_unique<Frame>();
    f->view = render_pose_view(heads, {2, 3}, 5000, 0, 1, tex, o);
    DisparityOptions d = LocatePipelineOptions::workcell_defaults().disparity;
    d.max_disparity = 112;
    DisparityEngine engine(d);
    const DisparityResult& r = engine.compute(f->view.scene.left, f->view.scene.right);
    f->disparity = r.disparity.clone();
    f->measured = r.valid.clone();
  }
  return *f;
}

// HEADLOC_POSE_MODEL (optional) names another model file, e.g. an earlier one, to time it in
// the same way beside the same peer.
const PoseModel& shipped() {
  static const PoseModel m = [] {
    const char* other = std::getenv("HEADLOC_POSE_MODEL");
    return PoseModel::read(other != nullptr ? std::filesystem::path(other)
                                            : kRoot / "models/pose_default.yml.gz");
  }();
  return m;
}

// One head's estimate, the view at state.range(0) metres, with the estimator options given.
void time_estimate(benchmark::State& state, const PoseEstimatorOptions& options) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  const PoseEstimator est(shipped(), PoseCamera::from_rig(f.view.scene.rig), options);
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        est.estimate(f.disparity, f.measured, f.view.scene.left, f.view.center_given));
  }
}

// The default estimator (network models: the mirror mean on the moved window, three passes).
void BM_PoseEstimate(benchmark::State& state) { time_estimate(state, {}); }
BENCHMARK(BM_PoseEstimate)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// Without the mirror mean (the default until 2026-12-25: two network passes a head).
void BM_PoseEstimateNoMirror(benchmark::State& state) {
  PoseEstimatorOptions o;
  o.mirror_average = false;
  time_estimate(state, o);
}
BENCHMARK(BM_PoseEstimateNoMirror)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// The sixth pass's best variant (docs/pose.md, not the default): 2 alignment steps, the angles
// the mean of the two moved looks (three looks per head).
void BM_PoseEstimateTwoStepsMean(benchmark::State& state) {
  PoseEstimatorOptions o;
  o.alignment_steps = 2;
  o.average_aligned = true;
  time_estimate(state, o);
}
BENCHMARK(BM_PoseEstimateTwoStepsMean)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

void BM_PoseFeaturesWithIntensity(benchmark::State& state) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  PoseFeatureOptions o;
  o.intensity = true;
  const PoseCamera cam = PoseCamera::from_rig(f.view.scene.rig);
  for (auto _ : state) {
    benchmark::DoNotOptimize(extract_pose_features(f.disparity, f.measured, f.view.scene.left, cam,
                                                   f.view.center_given, o));
  }
}
BENCHMARK(BM_PoseFeaturesWithIntensity)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// The registration of the measured head points to the mean head (pose_registration.h; not in
// the estimator: docs/pose.md "Fifth pass"), from the estimator's pose, 300 points, 12 steps;
// the distance field is built once outside the loop.
void BM_PoseRegistration(benchmark::State& state) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  static const HeadDistanceField field = [] {
    const HeadLibrary heads = load_head_library(kRoot / "data/heads");
    return HeadDistanceField(
        head_surface_from_mesh(heads.neutral->vertices, heads.neutral->triangles), 0.004, 0.04);
  }();
  const PoseCamera cam = PoseCamera::from_rig(f.view.scene.rig);
  const auto start = PoseEstimator(shipped(), cam)
                         .estimate(f.disparity, f.measured, f.view.scene.left, f.view.center_given);
  const cv::Vec3d a = start ? start->angles_deg : cv::Vec3d(0, 0, 0);
  PoseRegistrationOptions o;
  o.tukey_m = 0.01;
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        register_head_pose(f.disparity, f.measured, cam, f.view.center_given, a, field, o));
  }
}
BENCHMARK(BM_PoseRegistration)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// Peer: OpenCV's HOG (64 x 64 window, 8 px cells, 16 px blocks) of the grey head window.
void BM_OpenCV_HogOfHeadWindow(benchmark::State& state) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  const PoseCamera cam = PoseCamera::from_rig(f.view.scene.rig);
  const auto feat = extract_pose_features(f.disparity, f.measured, f.view.scene.left, cam,
                                          f.view.center_given, PoseFeatureOptions{});
  const cv::Rect w = feat->window & cv::Rect(0, 0, f.disparity.cols, f.disparity.rows);
  const cv::HOGDescriptor hog({64, 64}, {16, 16}, {8, 8}, {8, 8}, 9);
  std::vector<float> out;
  for (auto _ : state) {
    cv::Mat grey, small;
    cv::cvtColor(f.view.scene.left(w), grey, cv::COLOR_BGR2GRAY);
    cv::resize(grey, small, {64, 64}, 0, 0, cv::INTER_AREA);
    hog.compute(small, out);
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_OpenCV_HogOfHeadWindow)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// The network of the shipped model (a network model), or one of the same shape with weights
// drawn at random for any other model; and a standardised grey window to run it on.
const PoseNet& bench_net() {
  static const PoseNet net = [] {
    if (shipped().regressor() == PoseRegressor::kCnn) return shipped().network();
    PoseNet n(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5});
    cv::RNG rng(1);
    for (PoseNetConv& l : n.conv()) rng.fill(l.weights, cv::RNG::NORMAL, 0.0, 0.1);
    for (PoseNetDense& d : n.dense()) rng.fill(d.weights, cv::RNG::NORMAL, 0.0, 0.05);
    n.prepare();
    return n;
  }();
  return net;
}

std::vector<float> bench_window() {
  const Frame& f = frame(1.0);
  PoseFeatureOptions o;
  o.intensity = o.pixels = true;
  const auto feat =
      extract_pose_features(f.disparity, f.measured, f.view.scene.left,
                            PoseCamera::from_rig(f.view.scene.rig), f.view.center_given, o);
  const float* p = feat->values.ptr<float>(0) + (feat->values.cols - 32 * 32);
  return {p, p + 32 * 32};
}

void BM_PoseNetForward(benchmark::State& state) {
  const PoseNet& net = bench_net();
  const std::vector<float> in = bench_window();
  std::vector<float> out(static_cast<size_t>(net.outputs()));
  // 0: the best kernels this processor has (AVX-512 where it has it), 1: the plain reference,
  // 2: AVX2 + FMA only (what a processor without AVX-512 runs), 3: plain loops, run-time layout.
  const int mode = static_cast<int>(state.range(0));
  const PoseNetSimd simd = mode == 2   ? PoseNetSimd::kAvx2
                           : mode == 3 ? PoseNetSimd::kPlain
                                       : PoseNetSimd::kBest;
  for (auto _ : state) {
    if (mode == 1) {
      net.forward_reference(in.data(), out.data());
    } else {
      net.forward(in.data(), out.data(), simd);
    }
    benchmark::DoNotOptimize(out.data());
  }
  static constexpr const char* kLabels[] = {"best", "reference", "avx2", "plain"};
  state.SetLabel(kLabels[mode]);
}
BENCHMARK(BM_PoseNetForward)->DenseRange(0, 3)->Unit(benchmark::kMicrosecond);

// Peer: the same layers and weights as a cv::dnn::Net (Convolution, ReLU, Pooling, InnerProduct;
// OpenCV's own backend on the CPU), one thread, on the same window. Its outputs are checked
// against ours before timing.
void BM_OpenCV_DnnForward(benchmark::State& state) {
  const PoseNet& n = bench_net();
  cv::dnn::Net net;
  int c = 1;
  for (size_t i = 0; i < n.conv().size(); ++i) {
    const PoseNetConv& l = n.conv()[i];
    cv::dnn::LayerParams p;
    p.set("kernel_size", l.size);
    p.set("pad", l.size / 2);
    p.set("stride", 1);
    p.set("num_output", l.filters);
    p.set("bias_term", true);
    const int shape[] = {l.filters, c, l.size, l.size};
    p.blobs = {cv::Mat(4, shape, CV_32F, const_cast<float*>(l.weights.ptr<float>(0))).clone(),
               l.bias.clone()};
    net.addLayerToPrev("conv" + std::to_string(i), "Convolution", p);
    cv::dnn::LayerParams relu;
    net.addLayerToPrev("relu" + std::to_string(i), "ReLU", relu);
    cv::dnn::LayerParams pool;
    pool.set("pool", "max");
    pool.set("kernel_size", 2);
    pool.set("stride", 2);
    net.addLayerToPrev("pool" + std::to_string(i), "Pooling", pool);
    c = l.filters;
  }
  for (size_t i = 0; i < n.dense().size(); ++i) {
    const PoseNetDense& d = n.dense()[i];
    cv::dnn::LayerParams p;
    p.set("num_output", d.weights.rows);
    p.set("bias_term", true);
    p.set("axis", 1);
    p.blobs = {d.weights.clone(), d.bias.clone()};
    net.addLayerToPrev("fc" + std::to_string(i), "InnerProduct", p);
    if (i + 1 < n.dense().size()) {
      cv::dnn::LayerParams relu;
      net.addLayerToPrev("fcrelu" + std::to_string(i), "ReLU", relu);
    }
  }
  net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  std::vector<float> in = bench_window();
  const int shape[] = {1, 1, 32, 32};
  const cv::Mat blob(4, shape, CV_32F, in.data());
  std::vector<float> ours(static_cast<size_t>(n.outputs()));
  n.forward(in.data(), ours.data());
  net.setInput(blob);
  const cv::Mat check = net.forward();
  for (int o = 0; o < n.outputs(); ++o) {
    if (std::abs(check.ptr<float>(0)[o] - ours[static_cast<size_t>(o)]) > 1e-3f) {
      state.SkipWithError("OpenCV's dnn and the pose network disagree");
      cv::setNumThreads(threads);
      return;
    }
  }
  for (auto _ : state) {
    net.setInput(blob);
    cv::Mat out = net.forward();
    benchmark::DoNotOptimize(out.data);
  }
  cv::setNumThreads(threads);
}
BENCHMARK(BM_OpenCV_DnnForward)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
