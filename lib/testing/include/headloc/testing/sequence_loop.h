// A scenario family played in memory for as long as asked (monitor-soak --family, issue 12's false
// stops per hour): no frame is written to disk. The family's script is rendered once per position
// of its cycle (family_cycle_seconds: machine_parts' part and door repeat every 12 s, the lighting
// families' script every sequence length), and every delivered frame gets its own sensor noise
// and the family's image effects for that position. So hours of frames cost a cycle's ray
// casting plus, per frame, a noise draw and the effects.
//
// What repeats and what does not: the ideal (noise-free) views and the truth of cycle position
// k mod N are reused; the sensor noise of frame k is drawn from seed noise_seed(k) (the renderer's
// per-frame seed, continued past the cycle), so no two delivered frames share a noise draw and
// none is a byte-identical repeat. The first loop's frames are exactly SequenceRenderer::render's
// (its cv::RNG noise). Later loops' ideal views are kept as 16-bit fixed point (1/64 grey level,
// rounding error at most 1/128 of a level before the noise of sigma 1.5 levels): 3.7 MB per
// 640x480 frame (both views), 1.1 GB for a 300-frame cycle, 1.3 GB for machine_parts' 360; their
// noise is the same model (Gaussian, the renderer's sigma, rounded and saturated to 8 bits) from
// the fast counter-based generator of fast_noise.h (seed noise_seed(k), stream 0 left, 1 right),
// written into reused buffers (a pool of views no delivered frame still holds), and the family's
// effects are applied as a table where they are one (RowToneMap: the lighting families; byte for
// byte what apply_sensor_effects gives), else by the renderer.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "headloc/io/frame_source.h"
#include "headloc/testing/sensor_effects.h"
#include "headloc/testing/sequence_eval.h"
#include "headloc/testing/sequence_families.h"

namespace headloc {

class SequenceLoopSource : public FrameSource {
 public:
  // cycle: the family, seed, image size, and in seconds the cycle's length (family_cycle_seconds).
  // frames: how many to deliver (then kEnd). textures and heads must outlive the source.
  // progress(delivered, frames) is called after each frame if set.
  SequenceLoopSource(const SequenceOptions& cycle, std::uint64_t frames,
                     const SyntheticTextures& textures, const HeadLibrary* heads = nullptr,
                     std::function<void(std::uint64_t, std::uint64_t)> progress = {});
  // The next frame: names "0", "1", ..., capture times now (steady clock, as ReplaySource's
  // rebased ones), recording times k x 0.033333333 s (a rendered replay's 33333333 ns steps),
  // never damaged.
  FrameRead read(std::chrono::milliseconds timeout) override;
  SourceStats stats() const override { return stats_; }
  std::string describe() const override;
  // The truth of every frame delivered so far (number = the frame's name), for score_sequence.
  const std::vector<TruthFrame>& truth() const { return truth_; }
  int cycle_frames() const { return renderer_.frames(); }
  const SequenceRenderer& renderer() const { return renderer_; }

 private:
  struct Position {
    bool rendered = false;
    cv::Mat left16, right16;  // the ideal views, CV_16UC3, grey level x 64
    std::optional<double> nearest_m;
    bool fault = false;
    bool identity_effects = true;    // the family has no image effect at this position
    std::optional<RowToneMap> tone;  // its effects as a table, where they are one
  };
  cv::Mat take_buffer();  // a pooled 8-bit view no delivered frame still holds, or a new one
  SequenceOptions cycle_;
  SequenceRenderer renderer_;
  std::uint64_t frames_;
  std::function<void(std::uint64_t, std::uint64_t)> progress_;
  std::vector<Position> positions_;
  std::vector<TruthFrame> truth_;
  std::vector<cv::Mat> pool_;
  SourceStats stats_;
};

}  // namespace headloc
