#include "headloc/testing/sequence_loop.h"

#include <algorithm>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/testing/fast_noise.h"

namespace headloc {

namespace {

constexpr double kFixedScale = 64.0;  // the ideal views kept as grey level x 64 in 16 bits
constexpr std::int64_t kFramePeriodNs = 33333333;  // as write_sequence's replays

constexpr std::uint32_t kLeftStream = 0, kRightStream = 1;  // add_fast_sensor_noise's streams
constexpr std::size_t kMaxPooled = 16;  // frame buffers kept for reuse (a frame takes two)

}  // namespace

cv::Mat SequenceLoopSource::take_buffer() {
  // A buffer nobody else holds (the frames handed out hold theirs until the monitor drops them;
  // OpenCV counts the holders atomically, the acquire load orders their last reads before ours).
  for (const cv::Mat& m : pool_)
    if (__atomic_load_n(&m.u->refcount, __ATOMIC_ACQUIRE) == 1) return m;
  cv::Mat m(renderer_.rig().image_size, CV_8UC3);
  if (pool_.size() < kMaxPooled) pool_.push_back(m);
  return m;
}

SequenceLoopSource::SequenceLoopSource(const SequenceOptions& cycle, std::uint64_t frames,
                                       const SyntheticTextures& textures, const HeadLibrary* heads,
                                       std::function<void(std::uint64_t, std::uint64_t)> progress)
    : cycle_(cycle),
      renderer_(cycle, textures, heads),
      frames_(frames),
      progress_(std::move(progress)),
      positions_(static_cast<std::size_t>(renderer_.frames())) {
  require_option(frames > 0, "frames", std::to_string(frames), ">= 1");
  require_option(!cycle.empty, "empty", "true", "a family with its people and effects");
  truth_.reserve(static_cast<std::size_t>(std::min<std::uint64_t>(frames, 10000000)));
}

FrameRead SequenceLoopSource::read(std::chrono::milliseconds) {
  FrameRead r;
  if (stats_.delivered >= frames_) {
    r.status = ReadStatus::kEnd;
    return r;
  }
  const std::uint64_t k = stats_.delivered;
  const int c = static_cast<int>(k % positions_.size());
  Position& p = positions_[static_cast<std::size_t>(c)];
  StereoFrame& f = r.frame;
  if (!p.rendered) {  // the first loop: the renderer's own frame, kept for the later loops
    SequenceFrame s = renderer_.render_noise_free(c);
    renderer_.finish_frame(s.scene.left_noise_free, s.scene.right_noise_free, c,
                           renderer_.noise_seed(static_cast<std::int64_t>(k)), f.left, f.right);
    s.scene.left_noise_free.convertTo(p.left16, CV_16UC3, kFixedScale);
    s.scene.right_noise_free.convertTo(p.right16, CV_16UC3, kFixedScale);
    for (const auto& d : s.distances_m)
      if (d && (!p.nearest_m || *d < *p.nearest_m)) p.nearest_m = d;
    p.fault = s.fault;
    p.rendered = true;
    const SensorEffects effects = renderer_.effects(c);
    p.identity_effects = effects.is_identity();
    if (!p.identity_effects) p.tone = row_tone_map(renderer_.rig(), effects);
  } else {  // later loops: the same noise model from the fast generator, into reused buffers
    const std::uint64_t seed = renderer_.noise_seed(static_cast<std::int64_t>(k));
    f.left = take_buffer();
    f.right = take_buffer();
    add_fast_sensor_noise(p.left16, kFixedScale, renderer_.noise_sigma(), seed, kLeftStream,
                          f.left);
    add_fast_sensor_noise(p.right16, kFixedScale, renderer_.noise_sigma(), seed, kRightStream,
                          f.right);
    if (p.tone) {
      p.tone->apply(f.left, f.right);
    } else if (!p.identity_effects) {
      renderer_.apply_effects(c, seed, f.left, f.right);
    }
  }
  const std::int64_t t_ns = static_cast<std::int64_t>(k) * kFramePeriodNs;
  f.t_left_ns = f.t_right_ns = steady_now_ns();  // rebased to now, as a replay's by default
  f.recording_time_s = static_cast<double>(t_ns) * 1e-9;
  f.name = std::to_string(k);
  f.sequence = k;
  TruthFrame t;
  t.number = static_cast<long>(k);
  t.t_s = *f.recording_time_s;
  t.nearest_m = p.nearest_m;
  t.fault = p.fault;
  truth_.push_back(t);
  ++stats_.delivered;
  r.status = ReadStatus::kFrame;
  if (progress_) progress_(stats_.delivered, frames_);
  return r;
}

std::string SequenceLoopSource::describe() const {
  return "family " + cycle_.family + " seed " + std::to_string(cycle_.seed) + " in memory (" +
         std::to_string(frames_) + " frames, a cycle of " + std::to_string(renderer_.frames()) +
         " rendered once, fresh sensor noise on every frame)";
}

}  // namespace headloc
