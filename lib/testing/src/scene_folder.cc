#include "headloc/testing/scene_folder.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/core/rig.h"
#include "headloc/testing/sensor_effects.h"
#include "people_internal.h"

namespace headloc {
namespace {

constexpr double kPi = render::kPi;
constexpr double kDeg = kPi / 180.0;
constexpr const char* kTruthFormat = "headloc-scene-truth";
constexpr int kTruthVersion = 1;

std::string num(double v) { return fixed(v, 4); }

// Where the renderer puts person's head: the centre (world) and world_from_head.
struct HeadFrame {
  cv::Vec3d center;
  cv::Matx33d rot;
};

HeadFrame head_frame(const SyntheticPerson& p, const SyntheticSceneOptions& o,
                     const SyntheticTextures& tex) {
  render::SceneParts parts;
  render::add_person(p, 0, o, tex, parts);
  const render::HeadPlacement& hp = parts.heads.at(0);
  const cv::Matx33d rot = hp.prim >= 0 ? parts.prims[static_cast<size_t>(hp.prim)].rot
                                       : parts.meshes[static_cast<size_t>(hp.meshes.at(0))].rot;
  return {hp.center, rot};
}

// The DESIGN.md reference frame at the head (columns x, y, z; y towards the camera centre).
cv::Matx33d reference_frame(const cv::Vec3d& head, const cv::Vec3d& camera) {
  const cv::Vec3d y = cv::normalize(camera - head);
  const cv::Vec3d up(0, 0, 1);
  const cv::Vec3d z = cv::normalize(up - up.dot(y) * y);
  const cv::Vec3d x = y.cross(z);
  return {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
}

// R = Rz(a) Rx(b) Ry(c): (a, b, c) in radians (pitch b in -pi/2..pi/2).
cv::Vec3d euler_zxy(const cv::Matx33d& r) {
  const double b = std::asin(std::clamp(r(2, 1), -1.0, 1.0));
  return {std::atan2(-r(0, 1), r(1, 1)), b, std::atan2(-r(2, 0), r(2, 2))};
}

cv::Matx33d zxy(const cv::Vec3d& e) {
  const double ca = std::cos(e[0]), sa = std::sin(e[0]), cb = std::cos(e[1]), sb = std::sin(e[1]);
  const double cc = std::cos(e[2]), sc = std::sin(e[2]);
  const cv::Matx33d rz(ca, -sa, 0, sa, ca, 0, 0, 0, 1), rx(1, 0, 0, 0, cb, -sb, 0, sb, cb);
  const cv::Matx33d ry(cc, 0, sc, 0, 1, 0, -sc, 0, cc);
  return rz * rx * ry;
}

double wrap(double a) { return std::remainder(a, 2 * kPi); }

cv::Vec3d pose_of(const HeadFrame& f, const cv::Vec3d& camera) {
  return euler_zxy(reference_frame(f.center, camera).t() * f.rot) / kDeg;
}

// The person and the camera of options, before the placement.
SyntheticSceneOptions base_scene(const SingleSceneOptions& o, std::shared_ptr<const HeadMesh> mesh,
                                 const SyntheticTextures& tex) {
  std::mt19937_64 rng(o.seed * 0x9E3779B97F4A7C15ull + 0x5CE7Eull);
  const auto pick = [&](size_t n) { return static_cast<int>(rng() % std::max<size_t>(1, n)); };
  SyntheticSceneOptions s;
  s.image_size = o.image_size;
  s.focal_px = o.focal_px;
  s.baseline_m = o.baseline_m;
  s.camera_height_m = o.camera_height_m;
  s.tilt_rad = o.camera_pitch_deg * kDeg;
  s.floor_texture = pick(tex.surfaces.size());
  s.back_wall_texture = pick(tex.surfaces.size());
  s.side_wall_texture = pick(tex.surfaces.size());
  s.seed = o.seed;
  s.threads = o.threads;
  SyntheticPerson p;
  p.pose = o.posture;
  p.height_m = o.stature_m;
  p.head_mesh = 0;
  p.head_height_m = o.head_height_m > 0 ? o.head_height_m : mesh->head_height_m;
  p.skin_bgr = monk_skin_tone(o.skin_tone);
  p.hair = o.hair;
  p.headwear = o.headwear;
  const int hair = 8 + pick(100);
  p.hair_bgr = cv::Vec3b(static_cast<uchar>(hair * 0.7), static_cast<uchar>(hair * 0.85),
                         static_cast<uchar>(hair));
  p.clothes_index = pick(tex.surfaces.size());
  p.clothes_tint = cv::Vec3b(static_cast<uchar>(60 + pick(190)), static_cast<uchar>(60 + pick(190)),
                             static_cast<uchar>(60 + pick(190)));
  p.albedo_seed = rng();
  p.yaw_rad = wrap(o.body_yaw_deg.value_or(o.yaw_deg) * kDeg);
  s.head_meshes = {std::move(mesh)};
  s.people = {p};
  return s;
}

// The head rotation relative to the body that gives the asked pose at the current feet, seen
// from head_center (where the head was with the previous angles: the centre moves a little with
// the head's pitch, hence the fixed-point steps).
void set_head_angles(const SingleSceneOptions& o, const render::Camera& cam,
                     const cv::Vec3d& head_center, const SyntheticSceneOptions& s,
                     const SyntheticTextures& tex, SyntheticPerson& p) {
  p.head_yaw_rad = p.head_pitch_rad = p.head_roll_rad = 0.0;
  const HeadFrame level = head_frame(p, s, tex);  // the body's own head rotation (torso lean)
  const cv::Vec3d body = euler_zxy(level.rot);
  const cv::Matx33d want = reference_frame(head_center, cam.center) *
                           zxy(cv::Vec3d(o.yaw_deg, o.pitch_deg, o.roll_deg) * kDeg);
  const cv::Vec3d e = euler_zxy(want);
  p.head_yaw_rad = wrap(e[0] - body[0]);
  p.head_pitch_rad = -(e[1] - body[1]);
  p.head_roll_rad = e[2];
  const auto reach = [&](double v, double limit, const std::string& what) {
    if (std::abs(v) <= limit) return;
    throw OptionError("--yaw-deg, --pitch-deg, --roll-deg = " + num(o.yaw_deg) + ", " +
                      num(o.pitch_deg) + ", " + num(o.roll_deg) + " with --body-yaw-deg " +
                      num(o.body_yaw_deg.value_or(o.yaw_deg)) + ": the head would " + what + " " +
                      num(v / kDeg) +
                      " deg from the body (camera elevation and posture counted); " +
                      "the renderer allows " + num(limit / kDeg));
  };
  reach(p.head_yaw_rad, 1.6, "turn");
  reach(p.head_pitch_rad, 0.8, "pitch");
  reach(p.head_roll_rad, 0.8, "roll");
}

}  // namespace

cv::Vec3d synthetic_head_pose_deg(const SyntheticPerson& person, const SyntheticSceneOptions& o,
                                  const SyntheticTextures& textures) {
  return pose_of(head_frame(person, o, textures), render::make_camera(o, 0.0).center);
}

SyntheticPose parse_synthetic_pose(const std::string& name, const std::string& option) {
  std::string names;
  for (int k = 0; k <= static_cast<int>(SyntheticPose::kCarrying); ++k) {
    const auto pose = static_cast<SyntheticPose>(k);
    if (name == to_string(pose)) return pose;
    names += std::string(names.empty() ? "" : ", ") + to_string(pose);
  }
  throw OptionError(option + " = '" + name + "': expected one of " + names);
}

SyntheticHeadwear parse_synthetic_headwear(const std::string& name, const std::string& option) {
  if (name == "none") return SyntheticHeadwear::kNone;
  if (name == "cap") return SyntheticHeadwear::kCap;
  if (name == "hard-hat") return SyntheticHeadwear::kHardHat;
  throw OptionError(option + " = '" + name + "': expected none, cap or hard-hat");
}

HeadLibrary single_head_library(std::shared_ptr<const HeadMesh> mesh) {
  require_option(mesh && !mesh->triangles.empty(), "mesh", "empty", "a loaded head mesh");
  HeadLibrary lib;
  lib.neutral = mesh;
  lib.identities = {std::move(mesh)};
  return lib;
}

std::shared_ptr<const HeadMesh> load_worn_head_mesh(const std::filesystem::path& path,
                                                    const HeadMeshLoadOptions& options) {
  if (!options.texture.empty() && !std::filesystem::is_regular_file(options.texture)) {
    throw FileError(options.texture, "the head texture does not exist or is not a file");
  }
  auto mesh = std::make_shared<HeadMesh>(load_head_mesh(path, options));
  float lo = mesh->vertices[0][2], hi = lo;
  for (const cv::Vec3f& v : mesh->vertices) lo = std::min(lo, v[2]), hi = std::max(hi, v[2]);
  const double height = static_cast<double>(hi - lo);  // the whole mesh, neck included
  const double width = 2 * mesh->skull_half[0], depth = 2 * mesh->skull_half[1];
  const auto what = "the mesh is " + num(height) + " m high (+y), its skull (within " +
                    num(options.head_height_m) + " m of the top) " + num(width) + " m wide and " +
                    num(depth) + " m deep at --mesh-unit-m " + fixed(options.unit_m, 6);
  if (!(height >= 0.12 && height <= 1.2)) {
    const double unit = 0.25 / std::max(1e-12, height / options.unit_m);
    throw OptionError(path.string() + ": " + what +
                      ": expected a head 0.12..1.2 m high (a unit of about " + fixed(unit, 6) +
                      " m would make it 0.25 m)");
  }
  if (!(width >= 0.08 && width <= 0.40 && depth >= 0.08 && depth <= 0.40)) {
    throw OptionError(path.string() + ": " + what +
                      ": expected a skull 0.08..0.40 m wide and deep (is the mesh +y up, +z "
                      "forward? is --head-height-m right?)");
  }
  return mesh;
}

void SingleSceneOptions::validate() const {
  const auto size = std::to_string(image_size.width) + "x" + std::to_string(image_size.height);
  require_option(image_size.width >= 64 && image_size.height >= 48 && image_size.width <= 4096 &&
                     image_size.height <= 4096,
                 "--size", size, "64x48..4096x4096");
  const auto in = [](double v, double lo, double hi) {
    return std::isfinite(v) && v >= lo && v <= hi;
  };
  require_option(in(camera_height_m, 0.3, 10), "--camera-height-m", num(camera_height_m),
                 "0.3..10");
  require_option(in(camera_pitch_deg, 0, 80), "--camera-pitch-deg", num(camera_pitch_deg), "0..80");
  require_option(in(focal_px, 50, 10000), "--focal-px", num(focal_px), "50..10000");
  require_option(in(baseline_m, 0.01, 2), "--baseline-m", num(baseline_m), "0.01..2");
  require_option(in(distance_m, 0.4, 20), "--distance-m", num(distance_m), "0.4..20");
  require_option(in(lateral_m, -distance_m, distance_m), "--lateral-m", num(lateral_m),
                 "-distance..distance");
  require_option(in(yaw_deg, -180, 180), "--yaw-deg", num(yaw_deg), "-180..180");
  require_option(in(pitch_deg, -45, 45), "--pitch-deg", num(pitch_deg), "-45..45");
  require_option(in(roll_deg, -45, 45), "--roll-deg", num(roll_deg), "-45..45");
  if (body_yaw_deg) {
    require_option(in(*body_yaw_deg, -180, 180), "--body-yaw-deg", num(*body_yaw_deg), "-180..180");
  }
  require_option(in(stature_m, 0.9, 2.2), "--stature-m", num(stature_m), "0.9..2.2");
  require_option(head_height_m == 0 || in(head_height_m, 0.16, 0.30), "head_height_m",
                 num(head_height_m), "0 (the mesh's own) or 0.16..0.30");
  require_option(skin_tone >= 1 && skin_tone <= 10, "--skin-tone", std::to_string(skin_tone),
                 "1..10");
  require_option(threads >= 1 && threads <= 64, "--threads", std::to_string(threads), "1..64");
}

SyntheticSceneOptions single_scene_options(const SingleSceneOptions& o,
                                           std::shared_ptr<const HeadMesh> mesh,
                                           const SyntheticTextures& tex) {
  o.validate();
  require_option(mesh && !mesh->triangles.empty(), "head mesh", "empty", "a loaded mesh");
  const double mesh_h = mesh->head_height_m;
  require_option(o.head_height_m > 0 || (mesh_h >= 0.16 && mesh_h <= 0.30), "--head-height-m",
                 num(mesh_h), "0.16..0.30 (crown to chin of a person's head, metres)");
  SyntheticSceneOptions s = base_scene(o, std::move(mesh), tex);
  SyntheticPerson& p = s.people[0];
  const render::Camera cam = render::make_camera(s, 0.0);
  const double ct = std::cos(s.tilt_rad), st = std::sin(s.tilt_rad);
  const auto target = [&](double head_z) {  // the asked head centre, world, at that height
    const double y = (s.camera_height_m - head_z - o.distance_m * st) / ct;
    return render::left_to_world(cam, {o.lateral_m, y, o.distance_m});
  };
  const cv::Vec3d first = target(0.9 * o.stature_m);
  p.floor_xy_m = {first[0], first[1]};
  const cv::Vec3d want_left(o.lateral_m, 0, o.distance_m);
  cv::Vec3d center = head_frame(p, s, tex).center;
  for (int iteration = 0; iteration < 40; ++iteration) {
    set_head_angles(o, cam, center, s, tex, p);
    const HeadFrame f = head_frame(p, s, tex);
    center = f.center;
    const cv::Vec3d t = target(f.center[2]);
    const cv::Point2d step(t[0] - f.center[0], t[1] - f.center[1]);
    const cv::Vec3d pose = pose_of(f, cam.center);
    const cv::Vec3d left = render::world_to_left(cam, f.center);
    const bool placed = std::hypot(left[0] - want_left[0], left[2] - want_left[2]) < 1e-3 &&
                        std::abs(wrap((pose[0] - o.yaw_deg) * kDeg)) / kDeg < 0.01 &&
                        std::abs(pose[1] - o.pitch_deg) < 0.01 &&
                        std::abs(pose[2] - o.roll_deg) < 0.01;
    if (placed) {
      require_option(p.floor_xy_m.y >= 0.15, "--distance-m, --lateral-m",
                     num(o.distance_m) + ", " + num(o.lateral_m),
                     "a head the person can reach: the feet would be " + num(p.floor_xy_m.y) +
                         " m in front of the camera's foot (>= 0.15); pitch the camera less or "
                         "place the head farther");
      s.room_depth_m = std::max(8.0, p.floor_xy_m.y + 2.5);
      s.room_half_width_m = std::max(4.0, std::abs(p.floor_xy_m.x) + 1.5);
      return s;
    }
    p.floor_xy_m += step;
  }
  throw OptionError("--distance-m, --lateral-m = " + num(o.distance_m) + ", " + num(o.lateral_m) +
                    ": the head could not be placed there (no convergence in 40 steps)");
}

SyntheticScene render_single_scene(const SingleSceneOptions& o, const SyntheticSceneOptions& s,
                                   const SyntheticTextures& textures) {
  SyntheticScene scene = render_scene(s, textures);
  if (o.realistic_sensor) {
    const StereoPair ideal{scene.left, scene.right, {}, {}};
    const SensorEffectsResult r =
        apply_sensor_effects(ideal, scene.rig, realistic_sensor_effects(o.seed), o.seed + 1);
    scene.left = r.left;
    scene.right = r.right;
  }
  return scene;
}

SceneTruth scene_truth(const SyntheticScene& scene, const SyntheticSceneOptions& o,
                       const SyntheticTextures& textures) {
  SceneTruth t;
  t.image_size = o.image_size;
  t.focal_px = o.focal_px;
  t.baseline_m = o.baseline_m;
  t.camera_height_m = o.camera_height_m;
  t.camera_pitch_deg = o.tilt_rad / kDeg;
  t.seed = o.seed;
  t.render_ms = scene.render_ms;
  for (const SyntheticHead& h : scene.heads) {
    SceneHeadTruth ht;
    ht.person = h.person;
    ht.center_left = h.center_left;
    ht.depth_m = h.center_left[2];
    ht.range_m = cv::norm(h.center_left);
    const SyntheticPerson& p = o.people.at(static_cast<size_t>(h.person));
    ht.pose_deg = synthetic_head_pose_deg(p, o, textures);
    ht.posture = to_string(p.pose);
    ht.box_left = h.box_left;
    ht.visible_pixels = h.visible_pixels;
    ht.visible_fraction = h.visible_fraction;
    ht.in_image = h.in_image;
    t.heads.push_back(ht);
  }
  return t;
}

void write_scene_truth(const std::filesystem::path& path, const SceneTruth& t) {
  using nlohmann::json;
  json heads = json::array();
  for (const SceneHeadTruth& h : t.heads) {
    const cv::Rect& b = h.box_left;
    heads.push_back(
        {{"person", h.person},
         {"center", {h.center_left[0], h.center_left[1], h.center_left[2]}},
         {"depth_m", h.depth_m},
         {"range_m", h.range_m},
         {"pose",
          {{"yaw_deg", h.pose_deg[0]}, {"pitch_deg", h.pose_deg[1]}, {"roll_deg", h.pose_deg[2]}}},
         {"posture", h.posture},
         {"box", {b.x, b.y, b.width, b.height}},
         {"visible_pixels", h.visible_pixels},
         {"visible_fraction", h.visible_fraction},
         {"in_image", h.in_image}});
  }
  const json j = {{"format", kTruthFormat},
                  {"version", kTruthVersion},
                  {"camera",
                   {{"image_size", {t.image_size.width, t.image_size.height}},
                    {"focal_px", t.focal_px},
                    {"baseline_m", t.baseline_m},
                    {"height_m", t.camera_height_m},
                    {"pitch_deg", t.camera_pitch_deg}}},
                  {"head_mesh", t.head_mesh},
                  {"head_texture", t.head_texture},
                  {"seed", t.seed},
                  {"render_ms", t.render_ms},
                  {"heads", heads}};
  std::ofstream out(path);
  out << j.dump(2) << "\n";
  if (!out) throw FileError(path, "cannot write");
}

SceneTruth read_scene_truth(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "cannot open");
  SceneTruth t;
  try {
    const nlohmann::json j = nlohmann::json::parse(in);
    if (j.at("format").get<std::string>() != kTruthFormat || j.at("version").get<int>() != 1) {
      throw FileError(path, "format '" + j.at("format").get<std::string>() + "' version " +
                                std::to_string(j.at("version").get<int>()) + ": expected '" +
                                kTruthFormat + "' version " + std::to_string(kTruthVersion));
    }
    const auto& c = j.at("camera");
    t.image_size = {c.at("image_size").at(0).get<int>(), c.at("image_size").at(1).get<int>()};
    t.focal_px = c.at("focal_px").get<double>();
    t.baseline_m = c.at("baseline_m").get<double>();
    t.camera_height_m = c.at("height_m").get<double>();
    t.camera_pitch_deg = c.at("pitch_deg").get<double>();
    t.head_mesh = j.at("head_mesh").get<std::string>();
    t.head_texture = j.at("head_texture").get<std::string>();
    t.seed = j.at("seed").get<std::uint64_t>();
    t.render_ms = j.at("render_ms").get<double>();
    for (const auto& h : j.at("heads")) {
      SceneHeadTruth ht;
      ht.person = h.at("person").get<int>();
      for (int k = 0; k < 3; ++k) ht.center_left[k] = h.at("center").at(k).get<double>();
      ht.depth_m = h.at("depth_m").get<double>();
      ht.range_m = h.at("range_m").get<double>();
      const auto& pose = h.at("pose");
      ht.pose_deg = {pose.at("yaw_deg").get<double>(), pose.at("pitch_deg").get<double>(),
                     pose.at("roll_deg").get<double>()};
      ht.posture = h.at("posture").get<std::string>();
      const auto& b = h.at("box");
      ht.box_left = {b.at(0).get<int>(), b.at(1).get<int>(), b.at(2).get<int>(),
                     b.at(3).get<int>()};
      ht.visible_pixels = h.at("visible_pixels").get<int>();
      ht.visible_fraction = h.at("visible_fraction").get<double>();
      ht.in_image = h.at("in_image").get<bool>();
      t.heads.push_back(ht);
    }
  } catch (const nlohmann::json::exception& e) {
    throw FileError(path, std::string("is not a valid scene truth file: ") + e.what());
  }
  return t;
}

void write_scene_folder(const std::filesystem::path& dir, const SyntheticScene& scene,
                        const SceneTruth& truth) {
  if (std::filesystem::exists(dir)) throw FileError(dir, "exists: give a new folder");
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw FileError(dir, "cannot create: " + ec.message());
  save_image(dir / "left.png", scene.left);
  save_image(dir / "right.png", scene.right);
  write_rig(scene.rig, dir / "rig.yml");
  write_pfm(dir / "disparity.pfm", scene.disparity);
  write_scene_truth(dir / "truth.json", truth);
  std::ofstream csv(dir / "truth.csv");
  csv.precision(6);
  csv << "person,x,y,z,box_left,box_top,box_width,box_height,visible_fraction\n";
  for (const SceneHeadTruth& h : truth.heads) {
    csv << h.person << "," << h.center_left[0] << "," << h.center_left[1] << "," << h.center_left[2]
        << "," << h.box_left.x << "," << h.box_left.y << "," << h.box_left.width << ","
        << h.box_left.height << "," << h.visible_fraction << "\n";
  }
  if (!csv) throw FileError(dir / "truth.csv", "cannot write");
}

}  // namespace headloc
