// Scenario sequences for measuring the monitor as it runs (issue 12): each family is a scripted
// workcell situation, rendered frame by frame with the synthetic scene generator, with the truth
// monitor_eval scores against (truth.csv: see sequence_eval.h).
//
// The cell is the demo's (monitor-make-walkin): camera 2.4 m high, pitched 0.35 rad, focal 0.75 x
// image width, baseline 0.12 m; the hazard at world floor (0.3, 2.2) beside a robot base box.
// People are the articulated bodies of the scene generator in the family's poses (walking,
// standing, crouching or kneeling, carrying a box in front of the face, bending over a table),
// with ICT FaceKit mesh heads (one identity mix per person and seed) and Monk-scale skin tones
// when a HeadLibrary is given, else ellipsoid heads wearing face photos.
//
// The truth distance of a person is the floor distance from the hazard to the nearest point of
// the body (person_floor_distance: shoulders, hands, a carried box, a bending head), the quantity
// ISO 13855 and the monitor's zones answer to; truth.csv also keeps the feet's distance (feet_m).
//
// Rendering cost: the cell without people is ray cast once per sequence (SyntheticBackdrop) and
// each frame only ray casts the pixels its people and moving parts can cover.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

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
  cv::Mat left, right;  // 8-bit BGR, after the family's image effects
  // Per person: floor distance from the hazard to the nearest body part, and to the point between
  // the feet (nullopt: not in the cell this frame).
  std::vector<std::optional<double>> distances_m, feet_m;
  std::vector<SyntheticPose> poses;  // per person
  bool fault = false;                // FAULT is demanded on this frame
  SyntheticScene scene;              // the ideal render (truth heads etc.)
};

class SequenceRenderer {
 public:
  // heads: mesh heads for the people (nullptr: ellipsoid heads); must outlive the renderer, as
  // textures must.
  SequenceRenderer(const SequenceOptions& options, const SyntheticTextures& textures,
                   const HeadLibrary* heads = nullptr);
  int frames() const { return frames_; }
  // Renders frame i (0 <= i < frames()).
  SequenceFrame render(int i) const;
  // The hazard point in the left rectified camera frame (for the config).
  const cv::Vec3d& hazard_left() const { return hazard_left_; }
  const Rig& rig() const { return rig_; }
  // Milliseconds spent ray casting the cached cell (once, in the constructor).
  double backdrop_ms() const { return backdrop_ms_; }

 private:
  SequenceOptions options_;
  const SyntheticTextures& textures_;
  std::vector<std::shared_ptr<const HeadMesh>> head_meshes_;  // one per person slot
  SyntheticBackdrop backdrop_;
  double backdrop_ms_ = 0;
  int frames_ = 0;
  cv::Vec3d hazard_left_;
  Rig rig_;
};

// Renders a whole sequence into a replay folder: frames/, timestamps.csv (30 fps), rig.yml and
// truth.csv (frame,person,distance_m,fault,feet_m,pose). progress(i, n) after each frame if set.
void write_sequence(const SequenceOptions& options, const SyntheticTextures& textures,
                    const std::filesystem::path& out,
                    const std::function<void(int, int)>& progress = {},
                    const HeadLibrary* heads = nullptr);

}  // namespace headloc
