// Scenario sequences for measuring the monitor as it runs (issue 12): each family is a scripted
// workcell situation, rendered frame by frame with the synthetic scene generator, with the truth
// monitor_eval scores against (truth.csv: see sequence_eval.h).
//
// The cell is the demo's (monitor-make-walkin): camera 2.4 m high, pitched 0.35 rad, focal 0.75 x
// image width, baseline 0.12 m; the hazard at world floor (0.3, 2.2) beside a robot base box.
// Families that need what the generator cannot render yet (poses, meshes) approximate it and say
// so in `what`.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/synthetic_scene.h"

namespace headloc {

struct SequenceFamily {
  std::string name;
  std::string what;     // one line: what the family shows (and what it approximates)
  bool safe = false;    // nobody enters a zone: false stops and slows are counted here
  bool faults = false;  // has frames on which FAULT is demanded
};

// Every family, in a fixed order.
const std::vector<SequenceFamily>& sequence_families();
// The family of this name; throws OptionError listing the names.
const SequenceFamily& sequence_family(const std::string& name);

struct SequenceOptions {
  std::string family = "walkin";
  std::uint64_t seed = 1;  // varies paths, speeds, faces, clothes, noise
  double seconds = 10.0;   // length at 30 fps; 1..120
  cv::Size image_size{640, 480};
  bool empty = false;  // render the family's cell without people (and effects): background
  // Also pass every frame through a webcam-strength camera chain (realistic_sensor_effects of the
  // seed: lens and rig error, noise, Bayer, JPEG, ...), the same for the whole sequence.
  bool realistic_sensor = false;
  void validate() const;
};

// One rendered frame with its truth.
struct SequenceFrame {
  cv::Mat left, right;                             // 8-bit BGR, after the family's image effects
  std::vector<std::optional<double>> distances_m;  // per person: floor distance from the hazard
                                                   // (nullopt: not in the cell this frame)
  bool fault = false;                              // FAULT is demanded on this frame
  SyntheticScene scene;                            // the ideal render (truth heads etc.)
};

class SequenceRenderer {
 public:
  SequenceRenderer(const SequenceOptions& options, const SyntheticTextures& textures);
  int frames() const { return frames_; }
  // Renders frame i (0 <= i < frames()).
  SequenceFrame render(int i) const;
  // The hazard point in the left rectified camera frame (for the config).
  const cv::Vec3d& hazard_left() const { return hazard_left_; }
  const Rig& rig() const { return rig_; }

 private:
  SequenceOptions options_;
  const SyntheticTextures& textures_;
  int frames_ = 0;
  cv::Vec3d hazard_left_;
  Rig rig_;
};

// Renders a whole sequence into a replay folder: frames/, timestamps.csv (30 fps), rig.yml and
// truth.csv (frame,person,distance_m,fault). progress(i, n) after each frame if set.
void write_sequence(const SequenceOptions& options, const SyntheticTextures& textures,
                    const std::filesystem::path& out,
                    const std::function<void(int, int)>& progress = {});

}  // namespace headloc
