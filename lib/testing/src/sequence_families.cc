#include "headloc/testing/sequence_families.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/timer.h"
#include "headloc/io/replay.h"
#include "headloc/testing/sensor_effects.h"

namespace headloc {

namespace {

constexpr double kFps = 30.0;
constexpr double kPi = 3.14159265358979323846;
const cv::Point2d kHazard(0.3, 2.2);  // world floor position of the hazard (the demo's)
// machine_parts: a 0.35 x 0.35 x 1.3 m part 0.3 m beyond the hazard sweeping +-0.5 m across it
// every 4 s, and a door swinging every 6 s (family_machine_volumes is drawn from these).
constexpr double kPartSideM = 0.35, kPartHeightM = 1.3, kPartSweepM = 0.5, kPartOffsetYM = 0.3;
constexpr double kPartPeriodS = 4.0, kDoorPeriodS = 6.0;

const std::vector<SequenceFamily> kFamilies = {
    {"walkin", "one person walks from 3.6 m up to 0.4 m from the hazard and back out", false,
     false},
    {"run_in",
     "a person enters from the image's side border at 2 m/s and stops 0.5 m from the "
     "hazard",
     false, false},
    {"crouch",
     "a person walks to 1.2 m, crouches (odd seeds) or kneels (even seeds) at the machine, "
     "stands up and leaves",
     false, false},
    {"carry_box", "a person walks in carrying a box held up in front of the face", false, false},
    {"facing_away", "the walk-in with the person's back to the camera the whole time", false,
     false},
    {"next_to_machine",
     "a person walks along the robot base and stands 0.15 m from it, 0.7 m "
     "from the hazard",
     false, false},
    {"crossing", "two people cross in front of the hazard, 1.2 m and 2.5 m from it", false, false},
    {"child", "a child-sized person (1.15 m, smaller head) walks in to 0.5 m", false, false},
    {"reach_table",
     "a person walks up to a table beside the hazard and bends over it towards the hazard", false,
     false},
    {"machine_parts",
     "nobody; a machine part moves back and forth at the hazard and a door "
     "swings",
     true, false},
    {"lights_step",
     "a person stands 2.6 m out (warning zone) while the light steps +40% and "
     "then -40%",
     true, false},
    {"flicker",
     "a person stands 2.6 m out; 100 Hz light flicker beating with 30 fps (a 10 Hz "
     "gain ripple of +-25%)",
     true, false},
    {"exposure_drift", "a person stands 2.6 m out; the exposure drifts down to 55%", true, false},
    {"lens_covered",
     "a person stands 2.6 m out; from a third of the way a dark blob covers a "
     "third of the left lens (FAULT demanded from then)",
     false, true},
    {"bumped",
     "a person stands 2.6 m out; from a third of the way the right camera is turned by "
     "0.5-2 degrees (FAULT demanded from 1 s after the bump)",
     false, true},
};

struct Actor {
  SyntheticPerson person;
  bool present = true;
};

double lerp(double a, double b, double s) { return a + (b - a) * std::clamp(s, 0.0, 1.0); }

// Out and back: 0 -> 1 over the first half, 1 -> 0 over the second.
double there_and_back(double s) { return s < 0.5 ? 2 * s : 2 * (1 - s); }

cv::Point2d toward(const cv::Point2d& from, const cv::Point2d& to, double metres) {
  const cv::Point2d d = to - from;
  const double len = std::hypot(d.x, d.y);
  if (len <= metres) return to;
  return from + d * (metres / len);
}

SyntheticPerson person_at(const cv::Point2d& floor, std::mt19937_64& rng) {
  SyntheticPerson p;
  p.floor_xy_m = floor;
  p.face_index = static_cast<int>(rng() % 16);
  p.clothes_index = static_cast<int>(rng() % 8);
  p.height_m = std::uniform_real_distribution<double>(1.62, 1.88)(rng);
  p.pose = SyntheticPose::kStanding;
  // Skin (Monk tones 1..10), hair and the per-vertex albedo of a mesh head.
  const cv::Vec3b tone = monk_skin_tone(1 + static_cast<int>(rng() % 10));
  p.skin_bgr = tone;
  const int hair = 8 + static_cast<int>(rng() % 100);
  p.hair_bgr = cv::Vec3b(static_cast<uchar>(hair * 0.7), static_cast<uchar>(hair * 0.85),
                         static_cast<uchar>(hair));
  p.head_height_m = std::uniform_real_distribution<double>(0.215, 0.245)(rng);
  p.albedo_seed = rng();
  return p;
}

// The family's lighting, cover and bump for frame i of n (lib/testing sensor_effects), on top of
// the realistic camera chain when asked for.
SensorEffects family_effects(const SequenceOptions& o, int n, int i) {
  SensorEffects e = o.realistic_sensor ? realistic_sensor_effects(o.seed) : SensorEffects{};
  e.frame_index = i;
  if (o.empty) return e;  // the empty cell: the camera chain only (the background to learn)
  const std::string& f = o.family;
  const int onset = n / 3;
  if (f == "lights_step") {
    e.lighting.step_frame = onset;  // +40% at a third, then -40% of the original at two thirds
    e.lighting.step = i < 2 * n / 3 ? 0.4 : -0.4;
  } else if (f == "flicker") {
    e.lighting.flicker_hz = 100.0;  // mains light against 30 fps
    e.lighting.flicker_depth = 0.25;
  } else if (f == "exposure_drift") {
    e.lighting.drift_amplitude = 0.45;  // down to 55% and back over the sequence
    e.lighting.drift_period_s = std::max(1.0, 2.0 * n / 30.0);
  } else if (f == "lens_covered") {
    e.cover.camera = Camera::kLeft;
    e.cover.share = i >= onset ? 0.33 : 0.0;
    e.cover.center = {0.3, 0.6};
  } else if (f == "bumped") {
    std::mt19937_64 rng(o.seed * 31 + 7);
    const int axis = static_cast<int>(rng() % 3);
    e.bump.camera = Camera::kRight;
    e.bump.from_frame = onset;
    e.bump.axis = {axis == 0 ? 1.0 : 0.0, axis == 1 ? 1.0 : 0.0, axis == 2 ? 1.0 : 0.0};
    e.bump.angle_deg = std::uniform_real_distribution<double>(0.5, 2.0)(rng);
  }
  return e;
}

}  // namespace

const std::vector<SequenceFamily>& sequence_families() { return kFamilies; }

const SequenceFamily& sequence_family(const std::string& name) {
  for (const SequenceFamily& f : kFamilies)
    if (f.name == name) return f;
  std::string names;
  for (const SequenceFamily& f : kFamilies) names += (names.empty() ? "" : ", ") + f.name;
  throw OptionError("family '" + name + "' is not one of: " + names);
}

void SequenceOptions::validate() const {
  sequence_family(family);
  require_option(std::isfinite(seconds) && seconds >= 1 && seconds <= 120, "seconds",
                 std::to_string(seconds), "1..120");
  require_option(image_size.width >= 64 && image_size.height >= 48 && image_size.width <= 4096 &&
                     image_size.height <= 4096,
                 "image_size",
                 std::to_string(image_size.width) + "x" + std::to_string(image_size.height),
                 "64x48..4096x4096");
}

namespace {

SyntheticSceneOptions cell_options(const SequenceOptions& o) {
  SyntheticSceneOptions s;
  s.image_size = o.image_size;
  s.focal_px = 0.75 * o.image_size.width;
  s.threads = 2;
  SyntheticBox robot;  // the robot's base beside the hazard (as monitor-make-walkin)
  robot.floor_xy_m = {kHazard.x + 1.1, kHazard.y + 0.4};
  robot.size_m = {0.6, 0.6, 1.0};
  s.boxes = {robot};
  if (o.family == "reach_table") {
    SyntheticBox table;
    table.floor_xy_m = {kHazard.x - 0.3, kHazard.y + 0.8};
    table.size_m = {1.2, 0.6, 0.75};
    table.texture_index = 3;
    s.boxes.push_back(table);
  }
  return s;
}

// The people of frame i (s = i / (n - 1), t in seconds).
std::vector<SyntheticPerson> actors(const std::string& f, double s, double t, std::uint64_t seed) {
  std::mt19937_64 rng(seed * 7919 + 13);
  const double jitter = std::uniform_real_distribution<double>(-0.3, 0.3)(rng);
  SyntheticPerson p = person_at({kHazard.x - 0.2 + jitter, kHazard.y + 3.6}, rng);
  // Walking while the path moves, standing still at its ends.
  const auto moving = [](double a, double b) { return std::abs(a - b) > 1e-6; };
  const auto walk = [&](double far_m, double near_m) {
    const double eps = 0.01;
    const double y0 = lerp(far_m, near_m, there_and_back(s));
    const double y1 = lerp(far_m, near_m, there_and_back(std::min(1.0, s + eps)));
    p.floor_xy_m.y = kHazard.y + y0;
    p.pose = moving(y0, y1) ? SyntheticPose::kWalking : SyntheticPose::kStanding;
  };
  if (f == "walkin" || f == "facing_away" || f == "child" || f == "carry_box") {
    walk(3.6, f == "child" ? 0.5 : 0.4);
    if (f == "facing_away") p.yaw_rad = kPi;
    if (f == "child") {
      p.height_m = 1.15;
      p.head_height_m = 0.2;
      p.head_width_m = 0.15, p.head_depth_m = 0.17;
    }
    if (f == "carry_box") {
      p.pose = SyntheticPose::kCarrying;
      p.carried_box_lift_m = 0.45;  // the box from the chin to the eyes
    }
    return {p};
  }
  if (f == "run_in") {
    const cv::Point2d start(-3.6, kHazard.y + 2.0), stop(kHazard.x - 0.2, kHazard.y + 0.5);
    p.floor_xy_m = toward(start, stop, 2.0 * std::max(0.0, t - 0.5));
    p.pose = p.floor_xy_m == stop ? SyntheticPose::kStanding : SyntheticPose::kWalking;
    p.yaw_rad = -kPi / 2;  // facing its way
    return {p};
  }
  if (f == "crouch") {
    p.floor_xy_m.y = kHazard.y + lerp(3.6, 1.2, std::min(1.0, there_and_back(s) * 1.6));
    const bool low = s > 0.3 && s < 0.7;
    const bool still = there_and_back(s) * 1.6 >= 1.0;
    p.pose = low ? (seed % 2 == 1 ? SyntheticPose::kCrouching : SyntheticPose::kKneeling)
                 : (still ? SyntheticPose::kStanding : SyntheticPose::kWalking);
    return {p};
  }
  if (f == "next_to_machine") {
    p.floor_xy_m = {kHazard.x + 0.55, kHazard.y + lerp(3.6, 0.4, std::min(1.0, 2 * s))};
    p.pose = s < 0.5 ? SyntheticPose::kWalking : SyntheticPose::kStanding;
    return {p};
  }
  if (f == "crossing") {
    SyntheticPerson q = person_at({0, 0}, rng);
    p.floor_xy_m = {lerp(-2.2, 2.6, s), kHazard.y + 1.2};
    q.floor_xy_m = {lerp(2.6, -2.2, s), kHazard.y + 2.5};
    p.yaw_rad = -kPi / 2, q.yaw_rad = kPi / 2;
    p.pose = q.pose = SyntheticPose::kWalking;
    return {p, q};
  }
  if (f == "reach_table") {
    // Behind the table (seen from the camera), facing the camera and the hazard; bends over the
    // table towards the hazard for the middle of the sequence.
    p.floor_xy_m = {kHazard.x - 0.3, kHazard.y + lerp(3.6, 1.25, std::min(1.0, 2.5 * s))};
    p.pose = s < 0.4 ? SyntheticPose::kWalking
                     : (s < 0.85 ? SyntheticPose::kBending : SyntheticPose::kStanding);
    return {p};
  }
  if (f == "machine_parts") return {};
  p.floor_xy_m.y = kHazard.y + 2.6;  // lighting and fault families: standing in the warning zone
  return {p};
}

}  // namespace

SequenceRenderer::SequenceRenderer(const SequenceOptions& options,
                                   const SyntheticTextures& textures, const HeadLibrary* heads)
    : options_(options), textures_(textures) {
  options_.validate();
  frames_ = static_cast<int>(std::lround(options_.seconds * kFps));
  SyntheticSceneOptions s = cell_options(options_);
  if (heads != nullptr) {
    require_option(heads->neutral && !heads->identities.empty(), "heads", "empty",
                   "a loaded HeadLibrary");
    std::mt19937_64 rng(options_.seed * 4049 + 3);
    for (int k = 0; k < 2; ++k) {  // a mix of every identity per person slot, as workcell_scene
      std::vector<const HeadMesh*> ids;
      std::vector<double> w;
      for (const auto& id : heads->identities) {
        ids.push_back(id.get());
        w.push_back(std::normal_distribution<double>(0.0, 0.8)(rng));
      }
      head_meshes_.push_back(
          std::make_shared<const HeadMesh>(mix_head_meshes(*heads->neutral, ids, w)));
    }
  }
  const Stopwatch watch;
  backdrop_ = render_backdrop(s, textures_);
  backdrop_ms_ = watch.elapsed_ms();
  SyntheticPerson at_hazard;  // a head at the hazard's floor position, to get its point
  at_hazard.floor_xy_m = kHazard;
  s.people = {at_hazard};
  const SyntheticScene hz = render_scene(s, textures_, backdrop_);
  hazard_left_ = hz.heads[0].center_left;
  rig_ = hz.rig;
}

SequenceFrame SequenceRenderer::render_ideal(int i, bool keep_noise_free) const {
  require_option(i >= 0 && i < frames_, "frame", std::to_string(i),
                 "0.." + std::to_string(frames_ - 1));
  const std::string& f = options_.family;
  const double s = frames_ > 1 ? static_cast<double>(i) / (frames_ - 1) : 0.0;
  const double t = i / kFps;
  SyntheticSceneOptions o = cell_options(options_);
  std::vector<SyntheticPerson> people = actors(f, s, t, options_.seed);
  if (f == "machine_parts" && !options_.empty) {
    SyntheticBox part;  // a machine part sweeping past the hazard
    part.floor_xy_m = {kHazard.x + kPartSweepM * std::sin(2 * kPi * t / kPartPeriodS),
                       kHazard.y + kPartOffsetYM};
    part.size_m = {kPartSideM, kPartSideM, kPartHeightM};
    SyntheticBox door;  // a door swinging about its centre at the left wall
    door.floor_xy_m = {-2.2, 5.0};
    door.size_m = {0.9, 0.05, 2.0};
    door.yaw_rad = 1.0 * std::sin(2 * kPi * t / kDoorPeriodS);
    o.boxes.push_back(part);
    o.boxes.push_back(door);
  }
  if (!options_.empty) o.people = people;
  o.head_meshes = head_meshes_;
  for (std::size_t k = 0; k < o.people.size(); ++k) {
    o.people[k].clothes_tint = {90, 110, 160};
    if (!head_meshes_.empty()) o.people[k].head_mesh = static_cast<int>(k % head_meshes_.size());
  }
  o.seed = noise_seed(i);
  o.keep_noise_free = keep_noise_free;

  SequenceFrame out;
  out.scene = render_scene(o, textures_, backdrop_);
  for (const SyntheticPerson& p : o.people) {
    out.distances_m.push_back(person_floor_distance(p, kHazard, o, textures_));
    out.feet_m.push_back(cv::norm(p.floor_xy_m - kHazard));
    out.poses.push_back(p.pose);
  }
  const int onset = frames_ / 3;
  if (options_.empty) return out;
  if (f == "lens_covered") out.fault = i >= onset;
  if (f == "bumped") out.fault = i >= onset + static_cast<int>(kFps);  // rig_moved due in 1 s
  return out;
}

double SequenceRenderer::noise_sigma() const { return cell_options(options_).noise_sigma; }

SensorEffects SequenceRenderer::effects(int i) const {
  require_option(i >= 0 && i < frames_, "frame", std::to_string(i),
                 "0.." + std::to_string(frames_ - 1));
  return family_effects(options_, frames_, i);
}

void SequenceRenderer::apply_effects(int i, std::uint64_t noise_seed, cv::Mat& left,
                                     cv::Mat& right) const {
  const SensorEffects effects = this->effects(i);
  if (effects.is_identity()) return;
  StereoPair ideal;
  ideal.left = left;
  ideal.right = right;
  const SensorEffectsResult r = apply_sensor_effects(ideal, rig_, effects, noise_seed);
  left = r.left;
  right = r.right;
}

SequenceFrame SequenceRenderer::render(int i) const {
  SequenceFrame out = render_ideal(i, false);
  out.left = out.scene.left.clone();
  out.right = out.scene.right.clone();
  apply_effects(i, noise_seed(i), out.left, out.right);
  return out;
}

SequenceFrame SequenceRenderer::render_noise_free(int i) const { return render_ideal(i, true); }

void SequenceRenderer::finish_frame(const cv::Mat& left_f, const cv::Mat& right_f, int i,
                                    std::uint64_t noise_seed, cv::Mat& left, cv::Mat& right) const {
  require_option(i >= 0 && i < frames_, "frame", std::to_string(i),
                 "0.." + std::to_string(frames_ - 1));
  add_sensor_noise(left_f, right_f, noise_sigma(), noise_seed, left, right);
  apply_effects(i, noise_seed, left, right);
}

std::vector<FamilyMachineVolume> family_machine_volumes(const std::string& family,
                                                        double margin_m) {
  sequence_family(family);
  require_option(std::isfinite(margin_m) && margin_m >= 0 && margin_m <= 1, "margin_m",
                 std::to_string(margin_m), "0..1 m");
  if (family != "machine_parts") return {};
  // The part's centre sweeps x = kPartSweepM sin(), y = kPartOffsetYM from the hazard's foot (the
  // world's floor axes are the hazard floor frame's: the camera looks along world y, unturned).
  const double half = kPartSideM / 2 + margin_m;
  FamilyMachineVolume v;
  v.name = "part";
  v.x_m = {-kPartSweepM - half, kPartSweepM + half};
  v.y_m = {kPartOffsetYM - half, kPartOffsetYM + half};
  v.height_m = {0.0, kPartHeightM + margin_m};
  return {v};
}

std::string family_commissioning_yaml(const std::string& family, double margin_m) {
  const std::vector<FamilyMachineVolume> volumes = family_machine_volumes(family, margin_m);
  if (volumes.empty()) return {};
  const auto num = [](double x) {
    char b[32];
    std::snprintf(b, sizeof b, "%.4g", std::abs(x) < 5e-10 ? 0.0 : x);
    return std::string(b);
  };
  std::string y = "# The commissioned cell of family " + family +
                  " (monitor-make-sequence --commissioning): each moving part's swept space "
                  "over its program plus " +
                  num(margin_m) +
                  " m, from the family's geometry (docs/monitor.md, \"Machine volumes\").\n"
                  "restart_interlock: true\nmachine_volumes:\n";
  for (const FamilyMachineVolume& v : volumes)
    y += "  - {name: " + v.name + ", box: {x: [" + num(v.x_m[0]) + ", " + num(v.x_m[1]) +
         "], y: [" + num(v.y_m[0]) + ", " + num(v.y_m[1]) + "]}, height_m: [" + num(v.height_m[0]) +
         ", " + num(v.height_m[1]) + "]}\n";
  return y;
}

std::vector<std::uint64_t> commissioning_reset_frames(double hold_time_s) {
  require_option(std::isfinite(hold_time_s) && hold_time_s >= 0 && hold_time_s <= 60, "hold_time_s",
                 std::to_string(hold_time_s), "0..60 s");
  // The first press at once (it clears the volumes); the second once the start-up FAULT's hold
  // has run out on the replay clock (it restarts): the frame after hold_time_s of frames.
  return {0, static_cast<std::uint64_t>(std::ceil(hold_time_s * kFps - 1e-9)) + 1};
}

double family_cycle_seconds(const std::string& family, double seconds) {
  sequence_family(family);
  // The part (4 s) and the door (6 s) repeat together every 12 s; the other families' scripts
  // run over their sequence's length.
  if (family == "machine_parts") return 12.0;
  return seconds;
}

void write_sequence(const SequenceOptions& options, const SyntheticTextures& textures,
                    const std::filesystem::path& out, const std::function<void(int, int)>& progress,
                    const HeadLibrary* heads) {
  const SequenceRenderer r(options, textures, heads);
  ReplayRecorder rec(out, ".png");
  std::ofstream truth(out / "truth.csv");
  truth << "frame,person,distance_m,fault,feet_m,pose\n";
  truth.precision(6);
  for (int i = 0; i < r.frames(); ++i) {
    const SequenceFrame f = r.render(i);
    StereoFrame sf;
    sf.left = f.left;
    sf.right = f.right;
    sf.t_left_ns = 1000000000LL + static_cast<std::int64_t>(i) * 33333333LL;
    sf.t_right_ns = sf.t_left_ns;
    const std::string name = rec.write(sf);
    const int fault = f.fault ? 1 : 0;
    if (f.distances_m.empty()) truth << name << ",,," << fault << ",,\n";
    for (std::size_t k = 0; k < f.distances_m.size(); ++k) {
      truth << name << "," << k << ",";
      if (f.distances_m[k]) truth << *f.distances_m[k];
      truth << "," << fault << ",";
      if (f.feet_m[k]) truth << *f.feet_m[k];
      truth << "," << to_string(f.poses[k]) << "\n";
    }
    if (progress) progress(i + 1, r.frames());
  }
  write_rig(r.rig(), out / "rig.yml");
  if (!truth) throw FileError(out / "truth.csv", "cannot write");
}

}  // namespace headloc
