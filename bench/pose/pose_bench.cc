// Pose per head: features from a rendered view's disparity and the three regressors of the
// shipped model (models/pose_default.yml.gz), at 1 and 3 m; the OpenCV peer is cv::HOGDescriptor
// on the same head window (the classic OpenCV window descriptor), in the same run.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <vector>

#include <benchmark/benchmark.h>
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

void BM_PoseEstimate(benchmark::State& state) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  const PoseEstimator est(shipped(), PoseCamera::from_rig(f.view.scene.rig));
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        est.estimate(f.disparity, f.measured, f.view.scene.left, f.view.center_given));
  }
}
BENCHMARK(BM_PoseEstimate)->Arg(1)->Arg(3)->Unit(benchmark::kMicrosecond);

// The sixth pass's best variant (docs/pose.md, not the default): 2 alignment steps, the angles
// the mean of the two moved looks (three looks per head).
void BM_PoseEstimateTwoStepsMean(benchmark::State& state) {
  const Frame& f = frame(static_cast<double>(state.range(0)));
  PoseEstimatorOptions o;
  o.alignment_steps = 2;
  o.average_aligned = true;
  const PoseEstimator est(shipped(), PoseCamera::from_rig(f.view.scene.rig), o);
  for (auto _ : state) {
    benchmark::DoNotOptimize(
        est.estimate(f.disparity, f.measured, f.view.scene.left, f.view.center_given));
  }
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

}  // namespace

BENCHMARK_MAIN();
