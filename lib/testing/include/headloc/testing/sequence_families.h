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

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/sensor_effects.h"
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
  // Frame i without its sensor noise and image effects: left and right are empty, the scene's
  // left_noise_free and right_noise_free hold the ideal views (CV_32FC3); truth as render's.
  SequenceFrame render_noise_free(int i) const;
  // Frame i's images from its ideal views with the sensor noise of noise_seed and the family's
  // image effects (lighting, cover, bump) for frame i: with noise_seed(i), exactly render(i)'s
  // left and right; with another seed the same frame under an independent noise draw.
  void finish_frame(const cv::Mat& left_f, const cv::Mat& right_f, int i, std::uint64_t noise_seed,
                    cv::Mat& left, cv::Mat& right) const;
  // The family's image effects of frame i (lighting, cover, bump; the camera chain with
  // realistic_sensor), as finish_frame applies them.
  SensorEffects effects(int i) const;
  // Applies frame i's effects to an 8-bit pair (what finish_frame does after the noise).
  void apply_effects(int i, std::uint64_t noise_seed, cv::Mat& left, cv::Mat& right) const;
  // The sensor noise's standard deviation, grey levels (the cell's noise_sigma).
  double noise_sigma() const;
  // The sensor noise seed of frame i in render().
  std::uint64_t noise_seed(std::int64_t i) const {
    return options_.seed * 100003 + static_cast<std::uint64_t>(i);
  }
  // The hazard point in the left rectified camera frame (for the config).
  const cv::Vec3d& hazard_left() const { return hazard_left_; }
  const Rig& rig() const { return rig_; }
  // Milliseconds spent ray casting the cached cell (once, in the constructor).
  double backdrop_ms() const { return backdrop_ms_; }

 private:
  SequenceFrame render_ideal(int i, bool keep_noise_free) const;
  SequenceOptions options_;
  const SyntheticTextures& textures_;
  std::vector<std::shared_ptr<const HeadMesh>> head_meshes_;  // one per person slot
  SyntheticBackdrop backdrop_;
  double backdrop_ms_ = 0;
  int frames_ = 0;
  cv::Vec3d hazard_left_;
  Rig rig_;
};

// A machine volume of a family's commissioned cell (the monitor's machine_volumes key): a box in
// the hazard's floor frame (x, y, metres) from the floor's height_m[0] to height_m[1].
struct FamilyMachineVolume {
  std::string name;
  std::array<double, 2> x_m{}, y_m{}, height_m{};
};
// The family's moving machine parts' swept space over their whole program plus margin_m, from the
// family's geometry (the same constants the renderer moves them with; no frame is looked at):
// machine_parts has one, "part"; the other families none. Throws OptionError for an unknown
// family or a margin outside 0..1 m.
std::vector<FamilyMachineVolume> family_machine_volumes(const std::string& family,
                                                        double margin_m = 0.15);
// The YAML a config appends for the family's commissioned cell: restart_interlock: true and its
// machine_volumes (docs/monitor.md, "Machine volumes"); empty for a family without machine parts.
std::string family_commissioning_yaml(const std::string& family, double margin_m = 0.15);
// The operator's resets of the documented start-up procedure with machine volumes, as replay
// frames: the first press at once (frame 0, clears the volumes), the second after the start-up
// FAULT's hold (frame ceil(hold_time_s x 30) + 1, restarts). hold_time_s 0.3 -> {0, 10}.
std::vector<std::uint64_t> commissioning_reset_frames(double hold_time_s);
// The length after which the family's script repeats exactly (machine_parts: the part's 4 s and
// the door's 6 s, 12 s), else its sequence's seconds (its people and lighting script).
double family_cycle_seconds(const std::string& family, double seconds);

// Renders a whole sequence into a replay folder: frames/, timestamps.csv (30 fps), rig.yml and
// truth.csv (frame,person,distance_m,fault,feet_m,pose). progress(i, n) after each frame if set.
void write_sequence(const SequenceOptions& options, const SyntheticTextures& textures,
                    const std::filesystem::path& out,
                    const std::function<void(int, int)>& progress = {},
                    const HeadLibrary* heads = nullptr);

}  // namespace headloc
