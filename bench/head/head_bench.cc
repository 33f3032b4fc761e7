// Head localization speed per 640x480 frame, with OpenCV's Haar frontal-face cascade over the
// full frame as the peer in the same run (the seeds compare their pipeline with it).
//   BM_HeadSearch:            HeadLocator::locate on a precomputed disparity and skin mask
//   BM_HeadSearchNoGeometry:  the same without the floor look-up table (work saved by eq. 4)
//   BM_HeadSearchThreads/N:   the same with the slices searched on N threads
//   BM_Locate:                rectify + disparity + skin + heads (LocatePipeline::run)
//   BM_HaarFullFrame:         cv::CascadeClassifier::detectMultiScale on the whole grey frame
//   BM_StereoBMAlone:         cv::StereoBM(64, 9) alone on the rectified grey pair: the peer of
//                             BM_Locate (issue 11 item 4: the whole locate at most 1.0x it)
// BM_Locate and BM_StereoBMAlone take the thread count (ours: DisparityOptions::threads and
// cv::setNumThreads, which cv::remap uses; the peer: cv::setNumThreads).
#include <benchmark/benchmark.h>

#include <filesystem>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "headloc/head/head_locator.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_training.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/synthetic_scene.h"
#include "stereo_bm_peer.h"

namespace headloc {
namespace {

const std::filesystem::path kRoot(HEADLOC_SOURCE_DIR);
constexpr char kCascade[] = "/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml";

struct Frame {
  SyntheticScene scene;
  cv::Mat disparity, skin;
  SkinModel model;
  Frame() {
    const SyntheticTextures tex = load_synthetic_textures(kRoot / "data/faces");
    RandomSceneOptions ro;
    ro.min_people = 3;
    ro.max_people = 3;
    ro.min_posters = 1;
    scene = render_scene(random_scene_options(ro, 77, tex), tex);
    DisparityEngine engine(LocatePipelineOptions::workcell_defaults().disparity);
    disparity = engine.compute(scene.left, scene.right).disparity.clone();
    SkinTrainingInput input;
    input.pairs = pair_skin_photos({kRoot / "data/skin/pratheepan/FacePhoto"},
                                   {kRoot / "data/skin/pratheepan/GroundT_FacePhoto"})
                      .pairs;
    SkinTrainingOptions to = default_skin_training_options();
    to.rule_gate = false;
    to.baselines = false;
    model = train_skin_model(input, to).model;
    SkinClassifier(model).classify(scene.left, skin);
  }
};

const Frame& frame() {
  static const Frame f;
  return f;
}

// threads > 0: HeadLocatorOptions::threads and OpenCV's pool (else as they are).
void head_search(benchmark::State& state, bool geometry, bool photometric, int threads = 0) {
  const Frame& f = frame();
  HeadLocatorOptions o;
  if (threads > 0) {
    cv::setNumThreads(threads);
    o.threads = threads;
  }
  o.use_geometry = geometry;
  o.unreliable_left_px = LocatePipelineOptions::workcell_defaults().disparity.max_disparity;
  const HeadLocator locator(f.scene.rig, o);
  const cv::Mat right = photometric ? f.scene.right : cv::Mat();
  size_t heads = 0;
  double search_ms = 0;
  for (auto _ : state) {
    const HeadLocatorResult r = locator.locate(f.scene.left, f.disparity, f.skin, right);
    heads = r.heads.size();
    search_ms += r.timing.search_ms;
    benchmark::DoNotOptimize(heads);
  }
  state.counters["heads"] = static_cast<double>(heads);
  state.counters["search_ms"] = search_ms / static_cast<double>(state.iterations());
  state.counters["admitted_share"] = locator.geometry_admitted_share();
}

// As the pipeline runs it: with the right image (the photometric relief fit).
void BM_HeadSearch(benchmark::State& state) { head_search(state, true, true); }
// The slices searched side by side (HeadLocatorOptions::threads, what the pipeline runs with its
// disparity engine's thread count).
void BM_HeadSearchThreads(benchmark::State& state) {
  head_search(state, true, true, static_cast<int>(state.range(0)));
}
void BM_HeadSearchBlockRelief(benchmark::State& state) { head_search(state, true, false); }
void BM_HeadSearchNoGeometry(benchmark::State& state) { head_search(state, false, true); }

void BM_Locate(benchmark::State& state) {
  const Frame& f = frame();
  const int threads = static_cast<int>(state.range(0));
  cv::setNumThreads(threads);
  LocatePipelineOptions options = LocatePipelineOptions::workcell_defaults();
  options.disparity.threads = threads;
  LocatePipeline pipeline(f.scene.rig, f.model, options);
  pipeline.run(f.scene.left, f.scene.right);  // buffers and tables exist before the timing
  double disparity_ms = 0, heads_ms = 0, search_ms = 0, verify_ms = 0;
  for (auto _ : state) {
    const LocateResult& r = pipeline.run(f.scene.left, f.scene.right);
    disparity_ms += r.timing.disparity_ms;
    heads_ms += r.timing.heads_ms;
    search_ms += r.heads.timing.search_ms;
    verify_ms += r.heads.timing.verify_ms;
    benchmark::DoNotOptimize(r.heads.heads.size());
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["disparity_ms"] = disparity_ms / n;
  state.counters["heads_ms"] = heads_ms / n;  // of which:
  state.counters["search_ms"] = search_ms / n;
  state.counters["verify_ms"] = verify_ms / n;
}

void BM_HaarFullFrame(benchmark::State& state) {
  const Frame& f = frame();
  cv::CascadeClassifier cascade;
  if (!cascade.load(kCascade)) {
    state.SkipWithError("cannot load the Haar cascade (Debian package opencv-data)");
    return;
  }
  cv::Mat grey;
  cv::cvtColor(f.scene.left, grey, cv::COLOR_BGR2GRAY);
  std::vector<cv::Rect> faces;
  for (auto _ : state) {
    cascade.detectMultiScale(grey, faces, 1.1, 3, 0, cv::Size(20, 20));
    benchmark::DoNotOptimize(faces.size());
  }
  state.counters["faces"] = static_cast<double>(faces.size());
}

// The rectified grey pair LocatePipeline matches (the same maps as its Rectifier).
void BM_StereoBMAlone(benchmark::State& state) {
  const Frame& f = frame();
  headloc::bench::run_stereo_bm_alone(state, f.scene.rig, f.scene.left, f.scene.right);
}

BENCHMARK(BM_HeadSearch)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_HeadSearchThreads)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_HeadSearchBlockRelief)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_HeadSearchNoGeometry)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Locate)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_HaarFullFrame)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StereoBMAlone)
    ->ArgName("threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace headloc

BENCHMARK_MAIN();
