// Per-frame cost of the monitor at 640x480, 64 disparities, side by side with OpenCV peers:
//  - Perception/Full:  rectify + SAD disparity + skin + head locator, full-frame head search.
//  - Perception/Roi:   the same with the head search restricted to the Kalman ROI (eq. 5), as the
//                      monitor runs once a track is confirmed (the seed's 17 vs 5 fps claim).
//  - OpenCvPeer:       cv::remap rectification + cv::StereoBM (64 disparities, block 9) + Haar
//                      frontal-face cascade on the left image.
//  - MonitorFrame vs StereoBMAlone: the whole per-frame processing of the monitor as it runs
//                      (HeadPerception::process with monitor_pipeline_options: rectify, SAD
//                      disparity, skin, heads; then Monitor::step: frame faults, tracking,
//                      presence on a learned background, the rig check with its feature check on
//                      every 3rd frame, zones, state machine) against cv::StereoBM(64, 9) alone on
//                      the rectified grey pair (issue 12 item 6: at most 1.0x). One frame per
//                      iteration, so the feature check is amortised over the frames as the monitor
//                      runs it; rig_features_ms is its cost on the frames where it runs. The
//                      argument is the thread count of both (ours: DisparityOptions::threads and
//                      cv::setNumThreads; the peer: cv::setNumThreads).
//  - MonitorFrameAttention: MonitorFrame with attention on (the shipped pose model per head).
//  - Presence / OpenCvPresencePeer: our floor-grid foreground volume vs cv::compare against the
//                      background + cv::connectedComponentsWithStats on the image-domain mask.
//  - FrameFaults / OpenCvFaultsPeer: our sparse black/saturated/frozen checks vs cv::mean,
//                      cv::countNonZero and cv::absdiff on the full grey images.
//  - LensCheck / LensCheckRectifiedGrid / OpenCvLensPeer: the partly-covered-lens check (sparse
//    grid, raw or the rig's rectified one, column sums, every
//                      tile against the other camera at every shift up to 128 px) vs the dense
//                      per-tile texture and grey of both images with OpenCV (cvtColor, Sobel,
//                      resize INTER_AREA to the tile grid), without any search over shifts.
//  - LiveView/SubmitOff, SubmitOn: the live view's cost on the processing thread per frame (no
//                      viewer: one atomic load; a viewer: copying the image into the mailbox).
//  - LiveView/RenderEncode vs OpenCvJpegPeer: drawing the annotated view (zones projected from
//                      the floor, hazard, a person, banner) and JPEG-encoding it, on the view's
//                      own thread, against cv::imencode of the plain image.
// Ratios: compare the times of each pair in the same run (docs/monitor.md).
// `monitor_bench --frames=N [--threads=T]` runs no benchmark: N monitor frames as BM_MonitorFrame
// runs them (run_monitor_frames) and N StereoBM computations (run_stereo_bm_frames), for
// instruction counts side by side (valgrind --tool=callgrind --toggle-collect=... ; the commands in
// docs/monitor.md), and prints the CPU time per frame of both.
#include <benchmark/benchmark.h>

#include <ctime>
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <string>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "head_perception.h"
#include "headloc/monitor/faults.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/lens_check.h"
#include "headloc/monitor/live_view.h"
#include "headloc/monitor/monitor.h"
#include "headloc/skin/skin_model.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/track/roi.h"
#include "stereo_bm_peer.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

struct Scenes {
  SyntheticScene empty, person;
  cv::Vec3d head_left;
};

const Scenes& scenes() {
  static const Scenes s = [] {
    Scenes r;
    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
    SyntheticSceneOptions o;
    o.threads = 2;
    r.empty = render_scene(o, tex);
    SyntheticPerson p;
    p.floor_xy_m = {0.2, 3.0};
    o.people = {p};
    o.seed = 2;
    r.person = render_scene(o, tex);
    r.head_left = r.person.heads[0].center_left;
    return r;
  }();
  return s;
}

StereoFrame frame_of(const SyntheticScene& s) {
  return {s.left, s.right, 0, 0, "0000", 0, std::nullopt};
}

void BM_Perception_Full(benchmark::State& state) {
  const Scenes& s = scenes();
  HeadPerception p(s.person.rig,
                   read_skin_model(fs::path(HEADLOC_SOURCE_DIR) / "models/skin_default.yml"));
  const StereoFrame f = frame_of(s.person);
  std::size_t heads = 0;
  std::map<std::string, double> stage_ms;
  for (auto _ : state) {
    const PerceptionResult r = p.process(f, SearchPlan{});
    heads = r.heads.size();
    for (const auto& [stage, ms] : r.stage_ms) stage_ms[stage] += ms;
  }
  for (const auto& [stage, ms] : stage_ms)
    state.counters[stage + "_ms"] = ms / static_cast<double>(state.iterations());
  state.counters["heads"] = static_cast<double>(heads);
}
BENCHMARK(BM_Perception_Full)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Perception_Roi(benchmark::State& state) {
  const Scenes& s = scenes();
  HeadPerception p(s.person.rig,
                   read_skin_model(fs::path(HEADLOC_SOURCE_DIR) / "models/skin_default.yml"));
  const StereoFrame f = frame_of(s.person);
  SearchPlan plan;
  plan.full_frame = false;
  plan.rois = {predict_roi(s.head_left, s.person.rig.P1, s.person.rig.image_size, RoiOptions{})};
  plan.area_share = plan.rois[0].area() / static_cast<double>(s.person.rig.image_size.area());
  std::size_t heads = 0;
  std::map<std::string, double> stage_ms;
  for (auto _ : state) {
    const PerceptionResult r = p.process(f, plan);
    heads = r.heads.size();
    for (const auto& [stage, ms] : r.stage_ms) stage_ms[stage] += ms;
  }
  for (const auto& [stage, ms] : stage_ms)
    state.counters[stage + "_ms"] = ms / static_cast<double>(state.iterations());
  state.counters["heads"] = static_cast<double>(heads);
  state.counters["roi_share"] = plan.area_share;
}
BENCHMARK(BM_Perception_Roi)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_OpenCvPeer(benchmark::State& state) {
  const Scenes& s = scenes();
  const Rig& rig = s.person.rig;
  cv::Mat m1x, m1y, m2x, m2y;
  cv::initUndistortRectifyMap(rig.K1, rig.D1, rig.R1, rig.P1, rig.image_size, CV_16SC2, m1x, m1y);
  cv::initUndistortRectifyMap(rig.K2, rig.D2, rig.R2, rig.P2, rig.image_size, CV_16SC2, m2x, m2y);
  cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(64, 9);
  cv::CascadeClassifier cascade(
      "/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml");
  if (cascade.empty()) {
    state.SkipWithError("no Haar cascade in /usr/share/opencv4/haarcascades");
    return;
  }
  cv::Mat l, r, gl, gr, disp;
  std::vector<cv::Rect> faces;
  for (auto _ : state) {
    cv::remap(s.person.left, l, m1x, m1y, cv::INTER_LINEAR);
    cv::remap(s.person.right, r, m2x, m2y, cv::INTER_LINEAR);
    cv::cvtColor(l, gl, cv::COLOR_BGR2GRAY);
    cv::cvtColor(r, gr, cv::COLOR_BGR2GRAY);
    bm->compute(gl, gr, disp);
    cascade.detectMultiScale(gl, faces, 1.1, 3, 0, cv::Size(24, 24));
  }
  state.counters["faces"] = static_cast<double>(faces.size());
}
BENCHMARK(BM_OpenCvPeer)->Unit(benchmark::kMillisecond)->UseRealTime();

// The cell the monitor guards in the rendered scene: the hazard 1.5 m behind the person, zones as
// in the walk-in of docs/monitor.md.
MonitorConfig bench_config(const SyntheticScene& scene) {
  MonitorConfig c;
  c.hazard_left = scene.heads[0].center_left + cv::Vec3d(0.4, 0.6, 1.5);
  c.zones = {{"approach", ZoneKind::kWarning, 2.5},
             {"near", ZoneKind::kSlow, 1.6},
             {"danger", ZoneKind::kStop, 0.9}};
  c.allow_short_stop_zone = true;
  c.faults.frozen_frames = 0;  // the benchmark repeats one pair
  c.faults.max_processing_ms = 10000;
  return c;
}

// The monitor as BM_MonitorFrame runs it: the pipeline with monitor_pipeline_options and a
// Monitor with a background learned from the pipeline's own disparity of the empty cell.
struct MonitorFrameSetup {
  // attention: config.attention on with the shipped pose model (each head's pose estimated).
  explicit MonitorFrameSetup(int threads, bool attention = false)
      : perception(scenes().person.rig,
                   read_skin_model(fs::path(HEADLOC_SOURCE_DIR) / "models/skin_default.yml"),
                   options_for(threads)),
        frame(frame_of(scenes().person)) {
    MonitorConfig config = bench_config(scenes().person);
    if (attention) {
      AttentionOptions a;
      a.pose_model = fs::path(HEADLOC_SOURCE_DIR) / "models/pose_default.yml.gz";
      a.stricter_within_m = 2.5;
      config.attention = a;
      perception.enable_pose(PoseModel::read(a.pose_model));
    }
    perception.warm_up();
    BackgroundLearner learner(config.presence);
    const StereoFrame empty = frame_of(scenes().empty);
    for (int i = 0; i < 3; ++i) learner.add(perception.process(empty, SearchPlan{}).disparity);
    monitor.emplace(config, scenes().person.rig, learner.finish());
  }
  static LocatePipelineOptions options_for(int threads) {
    LocatePipelineOptions options = monitor_pipeline_options(HeadSettings{});
    options.disparity.threads = threads;
    return options;
  }
  // One frame as the run loop steps it (the clock advances by 1/30 s).
  MonitorStep step(PerceptionResult& r) {
    const SearchPlan plan = monitor->plan_search(t_s);
    r = perception.process(frame, plan);
    MonitorStep s = monitor->step(frame, &r, "", 0, t_s);
    t_s += 1.0 / 30.0;
    return s;
  }
  HeadPerception perception;
  StereoFrame frame;
  std::optional<Monitor> monitor;
  double t_s = 0;
};

void monitor_frames(benchmark::State& state, bool attention) {
  const int threads = static_cast<int>(state.range(0));
  cv::setNumThreads(threads);
  MonitorFrameSetup setup(threads, attention);
  double features_ms = 0, perception_ms = 0, monitor_ms = 0;
  int feature_frames = 0;
  std::size_t people = 0;
  PerceptionResult r;
  std::map<std::string, double> stage_ms;
  for (auto _ : state) {
    const MonitorStep step = setup.step(r);
    perception_ms += r.time_ms;
    for (const auto& [stage, ms] : r.stage_ms) stage_ms[stage] += ms;
    // The disparity stage's breakdown (DisparityTiming). disp_other_ms: what the stage's timer
    // counts outside the engine's steps (the checks of the pair, the result's headers); with
    // threads > 1 confidence and fill overlap, so it is only meaningful at threads:1.
    const LocateTiming t = setup.perception.last_timing();
    const DisparityTiming& d = t.disparity_stages;
    stage_ms["disp_prefilter_interest"] += d.interest_ms;
    stage_ms["disp_cost"] += d.cost_ms;
    stage_ms["disp_refine"] += d.refine_ms;
    stage_ms["disp_confidence"] += d.confidence_ms;
    stage_ms["disp_fill"] += d.interpolate_ms;
    stage_ms["disp_other"] += t.disparity_ms - d.interest_ms - d.cost_ms - d.refine_ms -
                              d.confidence_ms - d.interpolate_ms;
    monitor_ms += step.monitor_ms;
    people = step.people.size();
    if (step.rig_check.features_run) {
      features_ms += step.rig_check.time_ms;
      ++feature_frames;
    }
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["perception_ms"] = perception_ms / n;
  for (const auto& [stage, ms] : stage_ms) state.counters[stage + "_ms"] = ms / n;
  state.counters["monitor_ms"] = monitor_ms / n;
  state.counters["rig_features_ms"] = feature_frames ? features_ms / feature_frames : 0.0;
  state.counters["feature_share"] = feature_frames / n;
  state.counters["people"] = static_cast<double>(people);
}
void BM_MonitorFrame(benchmark::State& state) { monitor_frames(state, false); }
BENCHMARK(BM_MonitorFrame)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// The same with attention on (issue 13 item 4): the pose of each head (the shipped model), the
// tracker's pose filter and the attention judgement with the zone rule; pose_ms is the pose stage.
void BM_MonitorFrameAttention(benchmark::State& state) { monitor_frames(state, true); }
BENCHMARK(BM_MonitorFrameAttention)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// StereoBM alone (64 disparities, block 9, OpenCV's defaults otherwise) on the rectified grey
// pair the monitor matches.
void BM_StereoBMAlone(benchmark::State& state) {
  const Scenes& s = scenes();
  headloc::bench::run_stereo_bm_alone(state, s.person.rig, s.person.left, s.person.right);
}
BENCHMARK(BM_StereoBMAlone)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_Presence(benchmark::State& state) {
  const Scenes& s = scenes();
  BackgroundLearner learner;
  learner.add(s.empty.disparity);
  const BackgroundModel bg = learner.finish();
  std::size_t blobs = 0;
  for (auto _ : state)
    blobs = find_foreground(s.person.disparity, bg, s.person.rig.Q, *s.person.rig.floor_plane,
                            s.head_left, PresenceOptions{})
                .blobs.size();
  state.counters["blobs"] = static_cast<double>(blobs);
}
BENCHMARK(BM_Presence)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_OpenCvPresencePeer(benchmark::State& state) {
  const Scenes& s = scenes();
  cv::Mat bg = s.empty.disparity.clone(), d = s.person.disparity.clone();
  const double inf = std::numeric_limits<double>::infinity();
  bg.setTo(0, bg == inf);
  d.setTo(0, d == inf);
  cv::Mat mask, labels, stats, centroids;
  int n = 0;
  for (auto _ : state) {
    cv::Mat bg_margin = bg + 1.5;
    cv::compare(d, bg_margin, mask, cv::CMP_GT);
    n = cv::connectedComponentsWithStats(mask, labels, stats, centroids);
  }
  state.counters["components"] = n;
}
BENCHMARK(BM_OpenCvPresencePeer)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_FrameFaults(benchmark::State& state) {
  const Scenes& s = scenes();
  FrameFaultDetector d;
  std::size_t n = 0;
  for (auto _ : state) {
    FrameFaultDetector::Input in{&s.person.left, &s.person.right, 0, 0, 0};
    n = d.check_frame(in).size();
  }
  state.counters["faults"] = static_cast<double>(n);
}
BENCHMARK(BM_FrameFaults)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_OpenCvFaultsPeer(benchmark::State& state) {
  const Scenes& s = scenes();
  cv::Mat g[2], prev[2], diff;
  double sum = 0;
  for (auto _ : state) {
    for (int i = 0; i < 2; ++i) {
      cv::cvtColor(i ? s.person.right : s.person.left, g[i], cv::COLOR_BGR2GRAY);
      sum += cv::mean(g[i])[0] + cv::countNonZero(g[i] >= 250);
      if (!prev[i].empty()) {
        cv::absdiff(g[i], prev[i], diff);
        sum += cv::mean(diff)[0];
      }
      prev[i] = g[i].clone();
    }
  }
  benchmark::DoNotOptimize(sum);
}
BENCHMARK(BM_OpenCvFaultsPeer)->Unit(benchmark::kMicrosecond)->UseRealTime();

// The lens check on the person scene, on the raw grid (nullptr) or the rig's rectified one.
void run_lens_check(benchmark::State& state, const LensGrid* grid) {
  const Scenes& s = scenes();
  const LensCheckOptions o;
  int obstructed = 0;
  for (auto _ : state) {
    const LensObstruction r = find_lens_obstruction(s.person.left, s.person.right, o, grid);
    obstructed = r.obstructed[0] + r.obstructed[1];
  }
  state.counters["obstructed"] = obstructed;
}

void BM_LensCheck(benchmark::State& state) { run_lens_check(state, nullptr); }
BENCHMARK(BM_LensCheck)->Unit(benchmark::kMicrosecond)->UseRealTime();

// The same on the rig's rectified grid (what the monitor runs since 2026-12-25): each sample read
// through the grid's map instead of at a fixed stride.
void BM_LensCheckRectifiedGrid(benchmark::State& state) {
  const LensGrid grid = rectified_lens_grid(scenes().person.rig, LensCheckOptions{}.stride);
  run_lens_check(state, &grid);
}
BENCHMARK(BM_LensCheckRectifiedGrid)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_OpenCvLensPeer(benchmark::State& state) {
  const Scenes& s = scenes();
  const cv::Size tiles(s.person.left.cols / 40, s.person.left.rows / 40);
  cv::Mat g, gx, gy, texture, texture_tiles, grey_tiles;
  double sum = 0;
  for (auto _ : state) {
    for (const cv::Mat* image : {&s.person.left, &s.person.right}) {
      cv::cvtColor(*image, g, cv::COLOR_BGR2GRAY);
      cv::Sobel(g, gx, CV_16S, 1, 0);
      cv::Sobel(g, gy, CV_16S, 0, 1);
      cv::convertScaleAbs(gx, gx);
      cv::convertScaleAbs(gy, gy);
      cv::add(gx, gy, texture, cv::noArray(), CV_16U);
      cv::resize(texture, texture_tiles, tiles, 0, 0, cv::INTER_AREA);
      cv::resize(g, grey_tiles, tiles, 0, 0, cv::INTER_AREA);
      sum += texture_tiles.at<std::uint16_t>(0, 0) + grey_tiles.at<std::uint8_t>(0, 0);
    }
  }
  benchmark::DoNotOptimize(sum);
}
BENCHMARK(BM_OpenCvLensPeer)->Unit(benchmark::kMicrosecond)->UseRealTime();

LiveViewGeometry view_geometry() {
  const Scenes& s = scenes();
  LiveViewGeometry g;
  const cv::Matx34d& p1 = s.person.rig.P1;
  g.K = cv::Matx33d(p1(0, 0), p1(0, 1), p1(0, 2), p1(1, 0), p1(1, 1), p1(1, 2), 0, 0, 1);
  g.floor = s.person.rig.floor_plane ? *s.person.rig.floor_plane : cv::Vec4d(0, -1, 0, 2.0);
  g.hazard_left = s.head_left + cv::Vec3d(0.6, 0.5, 0.4);
  g.zones = {{"approach", ZoneKind::kWarning, 2.6},
             {"near", ZoneKind::kSlow, 1.8},
             {"danger", ZoneKind::kStop, 1.0}};
  return g;
}

MonitorStep view_step() {
  MonitorStep step;
  step.state = SafetyState::kSlow;
  step.frame = "0042";
  PersonStatus p;
  p.track_id = 3;
  p.p_left = scenes().head_left;
  p.box = cv::Rect(300, 120, 60, 70);
  p.distance_m = 1.4;
  step.people = {p};
  step.nearest_m = 1.4;
  return step;
}

void BM_LiveView_SubmitOff(benchmark::State& state) {
  LiveView view(view_geometry());
  const MonitorStep step = view_step();
  for (auto _ : state) view.submit(step, scenes().person.left, true, 30.0);
  state.counters["rendered"] = static_cast<double>(view.rendered());
}
BENCHMARK(BM_LiveView_SubmitOff)->Unit(benchmark::kNanosecond)->UseRealTime();

void BM_LiveView_SubmitOn(benchmark::State& state) {
  LiveViewOptions o;
  o.max_fps = 0;  // every call copies (the default 15 fps cap would skip most)
  LiveView view(view_geometry(), o);
  view.add_viewer();
  const MonitorStep step = view_step();
  for (auto _ : state) view.submit(step, scenes().person.left, true, 30.0);
  state.counters["rendered"] = static_cast<double>(view.rendered());
  view.remove_viewer();
}
BENCHMARK(BM_LiveView_SubmitOn)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_LiveView_RenderEncode(benchmark::State& state) {
  const LiveViewGeometry g = view_geometry();
  const MonitorStep step = view_step();
  std::vector<std::uint8_t> jpeg;
  for (auto _ : state) {
    const cv::Mat v = render_live_view(g, scenes().person.left, true, step, 30.0);
    cv::imencode(".jpg", v, jpeg, {cv::IMWRITE_JPEG_QUALITY, 80});
  }
  state.counters["jpeg_kB"] = static_cast<double>(jpeg.size()) / 1024.0;
}
BENCHMARK(BM_LiveView_RenderEncode)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_OpenCvJpegPeer(benchmark::State& state) {
  std::vector<std::uint8_t> jpeg;
  for (auto _ : state)
    cv::imencode(".jpg", scenes().person.left, jpeg, {cv::IMWRITE_JPEG_QUALITY, 80});
  state.counters["jpeg_kB"] = static_cast<double>(jpeg.size()) / 1024.0;
}
BENCHMARK(BM_OpenCvJpegPeer)->Unit(benchmark::kMillisecond)->UseRealTime();

// --frames N: N frames of the monitor (MonitorFrameSetup::step) and N StereoBM computations on the
// same rectified grey pair, each after one warm-up, in two functions of their own so that an
// instruction count (valgrind --tool=callgrind, callgrind_annotate --inclusive=yes) compares them
// side by side; prints the CPU time of each per frame too.
double cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

__attribute__((noinline)) int run_monitor_frames(MonitorFrameSetup& setup, int frames) {
  PerceptionResult r;
  int feature_frames = 0;
  for (int i = 0; i < frames; ++i) feature_frames += setup.step(r).rig_check.features_run ? 1 : 0;
  return feature_frames;
}

__attribute__((noinline)) void run_stereo_bm_frames(const cv::Ptr<cv::StereoBM>& bm,
                                                    const cv::Mat& left, const cv::Mat& right,
                                                    cv::Mat& disparity, int frames) {
  for (int i = 0; i < frames; ++i) bm->compute(left, right, disparity);
}

int count_frames(int frames, int threads) {
  cv::setNumThreads(threads);
  MonitorFrameSetup setup(threads);
  PerceptionResult r;
  setup.step(r);
  const SyntheticScene& s = scenes().person;
  cv::Mat left, right, disparity;
  headloc::bench::rectified_grey_pair(s.rig, s.left, s.right, left, right);
  const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(64, 9);
  bm->compute(left, right, disparity);
  double t0 = cpu_ms();
  const int feature_frames = run_monitor_frames(setup, frames);
  const double monitor_ms = (cpu_ms() - t0) / frames;
  t0 = cpu_ms();
  run_stereo_bm_frames(bm, left, right, disparity, frames);
  const double bm_ms = (cpu_ms() - t0) / frames;
  std::cout << frames << " frames, " << threads << " thread(s): monitor " << monitor_ms
            << " ms CPU per frame (feature check on " << feature_frames << "), StereoBM " << bm_ms
            << " ms: " << monitor_ms / bm_ms << "x\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 0, threads = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a.rfind("--frames=", 0) == 0) frames = std::stoi(a.substr(9));
    if (a.rfind("--threads=", 0) == 0) threads = std::stoi(a.substr(10));
  }
  if (frames > 0) return count_frames(frames, threads);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
