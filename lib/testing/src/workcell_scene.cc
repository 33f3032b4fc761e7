#include "headloc/testing/workcell_scene.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "people_internal.h"
#include "render_internal.h"

namespace headloc {
namespace {

constexpr double kPi = render::kPi;
constexpr double kDeg = kPi / 180.0;

// Head centre height as a share of the stature, per pose (from scene_bodies.cc's proportions,
// measured on rendered people; the placement only needs it to keep heads in view).
double head_height_share(SyntheticPose pose) {
  switch (pose) {
    case SyntheticPose::kSitting:
      return 0.68;
    case SyntheticPose::kCrouching:
      return 0.62;
    case SyntheticPose::kKneeling:
      return 0.72;
    case SyntheticPose::kBending:
      return 0.70;
    default:
      return 0.95;
  }
}

struct Draw {
  std::mt19937_64 rng;
  double uni(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
  int pick(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); }
  template <class T>
  const T& from(const std::vector<T>& v) {
    return v[static_cast<size_t>(pick(0, static_cast<int>(v.size()) - 1))];
  }
  double normal(double s) { return std::normal_distribution<double>(0.0, s)(rng); }
};

void draw_camera(const WorkcellDomainSpec& spec, int k, Draw& d, WorkcellScene& ws) {
  const WorkcellMounting& m = spec.mountings[static_cast<size_t>(k) % spec.mountings.size()];
  const WorkcellLighting& l =
      spec.lightings[(static_cast<size_t>(k) / spec.mountings.size()) % spec.lightings.size()];
  SyntheticSceneOptions& o = ws.options;
  ws.mounting = m.name;
  ws.lighting = l.name;
  o.image_size = m.image_size;
  o.camera_height_m = d.uni(m.min_height_m, m.max_height_m);
  o.tilt_rad = d.uni(m.min_pitch_deg, m.max_pitch_deg) * kDeg;
  o.focal_px = d.uni(m.min_focal_px, m.max_focal_px);
  o.baseline_m = d.uni(m.min_baseline_m, m.max_baseline_m);
  o.light_dir = l.light_dir;
  o.light_ambient = d.uni(l.min_ambient, l.max_ambient);
  o.brightness = d.uni(l.min_brightness, l.max_brightness);
  o.room_depth_m = d.uni(6, 10);
  o.room_half_width_m = d.uni(3, 5);
  o.floor_texture = d.from(spec.textures);
  o.back_wall_texture = d.from(spec.textures);
  o.side_wall_texture = d.from(spec.textures);
}

std::shared_ptr<const HeadMesh> draw_head(const WorkcellDomainSpec& spec, const HeadLibrary& lib,
                                          Draw& d) {
  std::vector<const HeadMesh*> ids;
  std::vector<double> w;
  for (int i : spec.identities) {
    ids.push_back(lib.identities[static_cast<size_t>(i) % lib.identities.size()].get());
    w.push_back(d.normal(0.8));
  }
  return std::make_shared<const HeadMesh>(mix_head_meshes(*lib.neutral, ids, w));
}

SyntheticPerson draw_person(const WorkcellDomainSpec& spec, const WorkcellSceneOptions& wo, Draw& d,
                            WorkcellPersonInfo& info) {
  SyntheticPerson p;
  p.pose = static_cast<SyntheticPose>(d.pick(1, 8));
  info.child = d.uni(0, 1) < wo.child_probability;
  p.height_m = info.child ? d.uni(1.0, 1.4) : d.uni(1.55, 1.95);
  p.head_height_m = info.child ? d.uni(0.19, 0.21) : d.uni(0.215, 0.245);
  const double f = d.uni(0, 1);
  info.facing = f < 0.5 ? "facing" : (f < 0.8 ? "turned" : "away");
  const double sign = d.uni(0, 1) < 0.5 ? -1.0 : 1.0;
  p.yaw_rad =
      f < 0.5 ? d.uni(-0.5, 0.5) : (f < 0.8 ? sign * d.uni(0.5, 1.3) : sign * d.uni(2.3, 3.1));
  info.skin_tone = d.from(spec.skin_tones);
  const cv::Vec3b tone = monk_skin_tone(info.skin_tone);
  const double jitter = d.uni(0.93, 1.07);
  for (int c = 0; c < 3; ++c) {
    p.skin_bgr[c] = static_cast<uchar>(std::clamp(tone[c] * jitter, 1.0, 255.0));
  }
  const int hair = d.pick(8, 110);
  p.hair_bgr = cv::Vec3b(static_cast<uchar>(hair * 0.7), static_cast<uchar>(hair * 0.85),
                         static_cast<uchar>(hair));
  p.hair = d.uni(0, 1) < 0.9;
  const double hw = d.uni(0, 1);
  p.headwear = hw < 0.7 ? SyntheticHeadwear::kNone
                        : (hw < 0.85 ? SyntheticHeadwear::kCap : SyntheticHeadwear::kHardHat);
  const int hat = d.pick(0, 3);
  const cv::Vec3b hats[4] = {{30, 190, 235}, {240, 240, 240}, {40, 120, 240}, {160, 80, 30}};
  p.headwear_bgr = hats[hat];
  p.head_pitch_rad = d.uni(-0.2, 0.3);
  p.albedo_seed = d.rng();
  p.clothes_index = d.from(spec.textures);
  p.clothes_tint =
      cv::Vec3b(static_cast<uchar>(d.pick(50, 255)), static_cast<uchar>(d.pick(50, 255)),
                static_cast<uchar>(d.pick(50, 255)));
  info.place = d.from(spec.places);
  return p;
}

// The TRAIN-only places (workcell_scene.h: kPillar, kBeam, kClutter). xy: the floor point below
// the head's centre (pillar, beam) or the person's (clutter), dir: the unit floor vector from the
// camera's foot to it, head_z: the head centre's height; b has its yaw (local x across dir) and
// texture.
constexpr double kHeadHalfWidthM = 0.08;  // what a pillar in front covers a share of

// A post 0.1-0.3 m wide, 2.4-3.2 m high: beside the person (near face 0.1-0.6 m from the head's
// centre) or 0.3-0.7 m nearer the camera, its inner edge on the ray through the head at a share
// 0.05-0.4 of the head's width from one side (so it hides about that share of the head).
void add_pillar(cv::Point2d xy, cv::Point2d dir, Draw& d, SyntheticBox& b) {
  const cv::Point2d side(-dir.y, dir.x);
  const double w = d.uni(0.1, 0.3), s = d.uni(0, 1) < 0.5 ? -1.0 : 1.0;
  b.size_m = {w, d.uni(0.1, 0.3), d.uni(2.4, 3.2)};
  if (d.uni(0, 1) < 0.5) {
    b.floor_xy_m = xy + side * (s * (d.uni(0.1, 0.6) + w / 2)) + dir * d.uni(-0.15, 0.15);
    return;
  }
  const double r = cv::norm(xy), g = std::min(d.uni(0.3, 0.7), 0.5 * r);
  const double covered = d.uni(0.05, 0.4);
  // At the pillar's distance r - g the head's half width subtends kHeadHalfWidthM (r - g) / r.
  const double edge = s * kHeadHalfWidthM * (1 - 2 * covered) * (r - g) / r;
  b.floor_xy_m = xy * ((r - g) / r) + side * (edge + s * w / 2);
}

// A horizontal bar 1.2-2.5 m long across dir, its centre 0.3 m below to 0.25 m above the head's
// centre, 0.15-0.5 m behind the person (4-10 cm thick) or 0.3-0.6 m in front (at most 30% of
// the distance; 3-6 cm thick), shifted sideways by up to 0.4 m.
void add_beam(cv::Point2d xy, cv::Point2d dir, double head_z, Draw& d, SyntheticBox& b) {
  const cv::Point2d side(-dir.y, dir.x);
  const bool front = d.uni(0, 1) < 0.5;
  const double thick = front ? d.uni(0.03, 0.06) : d.uni(0.04, 0.1);
  b.size_m = {d.uni(1.2, 2.5), thick, thick};
  b.bottom_m = std::max(0.3, head_z + d.uni(-0.3, 0.25) - thick / 2);
  const double along =
      front ? -std::min(d.uni(0.3, 0.6), 0.3 * cv::norm(xy)) : d.uni(0.15, 0.5) + thick / 2;
  b.floor_xy_m = xy + dir * along + side * d.uni(-0.4, 0.4);
}

// 2-3 crates or carts 0.25-0.5 m wide and deep, 0.4 m to 0.15 m above the head's centre high,
// beside the body (0.2 m half width) with a gap of 0.05-0.3 m, each further out than the last on
// its side, up to 0.25 m before or behind the person.
void add_clutter(cv::Point2d xy, cv::Point2d dir, double head_z, const WorkcellDomainSpec& spec,
                 Draw& d, SyntheticBox b, SyntheticSceneOptions& o) {
  const cv::Point2d side(-dir.y, dir.x);
  double reach[2] = {0.2, 0.2};  // the outer edge taken so far on each side
  const int n = d.pick(2, 3);
  for (int i = 0; i < n; ++i) {
    const int s = d.uni(0, 1) < 0.5 ? 0 : 1;
    if (i > 0) b.texture_index = d.from(spec.textures);
    b.size_m = {d.uni(0.25, 0.5), d.uni(0.25, 0.5), std::max(0.4, d.uni(0.4, head_z + 0.15))};
    const double centre = reach[s] + d.uni(0.05, 0.3) + b.size_m[0] / 2;
    reach[s] = centre + b.size_m[0] / 2;
    b.floor_xy_m = xy + side * ((s ? 1.0 : -1.0) * centre) + dir * d.uni(-0.25, 0.25);
    o.boxes.push_back(b);
  }
}

// The furniture that makes a place around the person at floor xy (dir: unit floor vector from the
// camera's foot to the person), with the person's head centre at height head_z.
void add_place(WorkcellPlace place, cv::Point2d xy, cv::Point2d dir, double head_z,
               const WorkcellDomainSpec& spec, Draw& d, SyntheticSceneOptions& o) {
  const double yaw = std::atan2(dir.y, dir.x) - kPi / 2;  // local +y along dir
  const cv::Point2d side(-dir.y, dir.x);
  SyntheticBox b;
  b.yaw_rad = yaw;
  b.texture_index = d.from(spec.textures);
  switch (place) {
    case WorkcellPlace::kWall:
    case WorkcellPlace::kShelf: {
      const double gap = d.uni(0.2, 0.6);
      b.shelf = place == WorkcellPlace::kShelf;
      b.size_m = b.shelf ? cv::Vec3d(d.uni(1.0, 1.6), 0.4, d.uni(1.7, 2.2))
                         : cv::Vec3d(d.uni(1.6, 3.0), 0.08, d.uni(2.0, 2.6));
      b.floor_xy_m = xy + dir * (gap + 0.12 + b.size_m[1] / 2);
      break;
    }
    case WorkcellPlace::kMachineTop:
      b.size_m = {d.uni(0.6, 1.0), d.uni(0.6, 1.0), std::max(0.3, head_z + d.uni(-0.15, 0.05))};
      b.floor_xy_m =
          xy + side * ((d.uni(0, 1) < 0.5 ? -1 : 1) * (0.2 + b.size_m[0] / 2 + d.uni(0.05, 0.3)));
      break;
    case WorkcellPlace::kHidden:
      b.size_m = {d.uni(0.5, 0.9), d.uni(0.3, 0.6), std::max(0.3, head_z + d.uni(-0.45, 0.05))};
      b.floor_xy_m = xy - dir * d.uni(0.45, 0.8) + side * d.uni(-0.3, 0.3);
      break;
    case WorkcellPlace::kPillar:
      add_pillar(xy, dir, d, b);
      break;
    case WorkcellPlace::kBeam:
      add_beam(xy, dir, head_z, d, b);
      break;
    case WorkcellPlace::kClutter:
      add_clutter(xy, dir, head_z, spec, d, b, o);
      return;
    default:
      return;
  }
  o.boxes.push_back(b);
}

// Puts the person where its head is in view (or, for kBorder, cut by the image border), feet at
// least 0.7 m from everyone else's. False after too many tries.
bool place_person(SyntheticPerson& p, const WorkcellPersonInfo& info,
                  const WorkcellSceneOptions& wo, Draw& d, std::vector<cv::Point2d>& taken,
                  SyntheticSceneOptions& o) {
  const render::Camera cam = render::make_camera(o, 0.0);
  const double w = o.image_size.width, h = o.image_size.height;
  const double head_z = p.height_m * head_height_share(p.pose);
  for (int attempt = 0; attempt < 200; ++attempt) {
    const double depth = d.uni(wo.min_head_depth_m, wo.max_head_depth_m);
    const bool border = info.place == WorkcellPlace::kBorder;
    const double u = border ? (d.uni(0, 1) < 0.5 ? d.uni(-0.02, 0.04) : d.uni(0.96, 1.02)) * w
                            : d.uni(0.06, 0.94) * w;
    const double y =
        (o.camera_height_m - head_z - depth * std::sin(o.tilt_rad)) / std::cos(o.tilt_rad);
    const cv::Vec3d p_left((u - cam.cx) * depth / cam.f, y, depth);
    const double pv = cam.cy + cam.f * y / depth, r = cam.f * 0.16 / depth;
    if (pv - r < 2 || pv + r > h - 2) continue;
    const cv::Vec3d world = render::left_to_world(cam, p_left);
    const cv::Point2d xy(world[0], world[1]);
    if (std::abs(xy.x) > o.room_half_width_m - 0.5 || xy.y < 0.4 || xy.y > o.room_depth_m - 1.0) {
      continue;
    }
    if (!std::all_of(taken.begin(), taken.end(),
                     [&](cv::Point2d q) { return cv::norm(q - xy) >= 0.7; })) {
      continue;
    }
    p.floor_xy_m = xy;
    taken.push_back(xy);
    return true;
  }
  return false;
}

void add_poster(const WorkcellDomainSpec& spec, Draw& d, SyntheticSceneOptions& o) {
  SyntheticPoster p;
  p.group_photo = d.uni(0, 1) < 0.3;
  p.width_m = p.group_photo ? d.uni(0.8, 1.3) : d.uni(0.2, 0.4);
  p.height_m = p.width_m * (p.group_photo ? 0.75 : 1.3);
  p.bottom_m = d.uni(1.0, 1.6);
  p.image_index = p.group_photo ? d.pick(0, 10) : d.from(spec.poster_faces);
  p.floor_xy_m = {d.uni(-o.room_half_width_m + 1, o.room_half_width_m - 1), o.room_depth_m - 0.05};
  p.yaw_rad = 0;
  o.posters.push_back(p);
}

}  // namespace

cv::Vec3b monk_skin_tone(int tone) {
  require_option(tone >= 1 && tone <= 10, "skin tone", std::to_string(tone), "1..10");
  static constexpr int kRgb[10] = {0xf6ede4, 0xf3e7db, 0xf7ead0, 0xeadaba, 0xd7bd96,
                                   0xa07e56, 0x825c43, 0x604134, 0x3a312a, 0x292420};
  const int c = kRgb[tone - 1];
  return {static_cast<uchar>(c & 0xff), static_cast<uchar>((c >> 8) & 0xff),
          static_cast<uchar>(c >> 16)};
}

HeadLibrary load_head_library(const std::filesystem::path& dir, int max_vertices) {
  namespace fs = std::filesystem;
  HeadLibrary lib;
  HeadMeshLoadOptions lo;
  lo.max_vertices = max_vertices;
  lib.neutral =
      std::make_shared<const HeadMesh>(load_head_mesh(dir / "generic_neutral_mesh.obj.gz", lo));
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("identity", 0) == 0 && n.size() > 7 && n.substr(n.size() - 7) == ".obj.gz") {
      files.push_back(e.path());
    }
  }
  if (ec) throw FileError(dir, "cannot list the head meshes: " + ec.message());
  std::sort(files.begin(), files.end());
  if (files.empty()) throw FileError(dir, "holds no identity*.obj.gz head mesh");
  for (const auto& f : files)
    lib.identities.push_back(std::make_shared<const HeadMesh>(load_head_mesh(f, lo)));
  return lib;
}

void add_procedural_textures(SyntheticTextures& t) {
  cv::RNG rng(20261216);
  cv::Mat noise(32, 32, CV_8UC3), blotch;
  rng.fill(noise, cv::RNG::UNIFORM, 40, 220);
  cv::resize(noise, blotch, {256, 256}, 0, 0, cv::INTER_CUBIC);
  t.surfaces.push_back(blotch);
  cv::Mat grating(256, 256, CV_8UC3);
  for (int v = 0; v < 256; ++v) {
    for (int u = 0; u < 256; ++u) {
      const uchar g = (u / 8) % 2 ? 210 : 60;  // bars 8 px wide: a period of 1/16 of a tile
      grating.at<cv::Vec3b>(v, u) = {g, g, static_cast<uchar>(g * 0.95)};
    }
  }
  t.surfaces.push_back(grating);
  cv::Mat white(256, 256, CV_8UC3, cv::Scalar(232, 236, 238));
  cv::Mat faint(256, 256, CV_8UC3);
  rng.fill(faint, cv::RNG::NORMAL, 0, 1.5);
  t.surfaces.push_back(white + faint);
}

SyntheticTextures load_workcell_textures(const std::filesystem::path& dir) {
  SyntheticTextures t = load_synthetic_textures(dir);
  add_procedural_textures(t);
  return t;
}

const char* to_string(WorkcellDomain d) { return d == WorkcellDomain::kTrain ? "train" : "test"; }

bool WorkcellMix::empty() const {
  return std::all_of(std::begin(shares), std::end(shares), [](double s) { return s == 0; });
}

std::string WorkcellMix::describe() const {
  std::string out;
  for (int i = 0; i < kWorkcellMixKindCount; ++i) {
    if (shares[i] == 0) continue;
    if (!out.empty()) out.push_back(',');
    out.append(kWorkcellMixKinds[i]).push_back(':');
    out.append(significant(shares[i]));
  }
  return out;
}

int WorkcellMix::kind_at(double u) const {
  double sum = 0;
  for (int i = 0; i < kWorkcellMixKindCount; ++i) {
    sum += shares[i];
    if (shares[i] > 0 && u < sum) return i + 1;
  }
  return 0;
}

WorkcellMix parse_workcell_mix(const std::string& text) {
  WorkcellMix mix;
  bool given[kWorkcellMixKindCount] = {};
  std::istringstream in(text);
  std::string item;
  int items = 0;
  while (std::getline(in, item, ',')) {
    ++items;
    const size_t c = item.find(':');
    const auto bad = [&](const std::string& why) {
      std::string message = "--train-mix ";
      message.append(item).append(": ").append(why);
      return OptionError(message);
    };
    if (c == std::string::npos) throw bad("expected KIND:SHARE");
    const std::string kind = item.substr(0, c), value = item.substr(c + 1);
    const auto* k = std::find_if(std::begin(kWorkcellMixKinds), std::end(kWorkcellMixKinds),
                                 [&](const char* n) { return kind == n; });
    if (k == std::end(kWorkcellMixKinds))
      throw bad("expected border, near, pillar, beam or clutter");
    const auto i = static_cast<size_t>(k - std::begin(kWorkcellMixKinds));
    if (given[i]) throw bad("the kind is given twice");
    given[i] = true;
    size_t used = 0;
    double share = -1;
    try {
      share = std::stod(value, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != value.size() || !(share >= 0 && share <= 1))
      throw bad("share in 0..1");
    mix.shares[i] = share;
  }
  if (items == 0) throw OptionError("--train-mix " + text + ": expected KIND:SHARE,...");
  double sum = 0;
  for (double s : mix.shares) sum += s;
  if (sum > 1) throw OptionError("--train-mix " + text + ": shares sum above 1");
  return mix;
}

WorkcellPlace parse_workcell_place(const std::string& n) {
  const std::pair<const char*, WorkcellPlace> names[] = {
      {"open", WorkcellPlace::kOpen},      {"wall", WorkcellPlace::kWall},
      {"shelf", WorkcellPlace::kShelf},    {"machine-top", WorkcellPlace::kMachineTop},
      {"hidden", WorkcellPlace::kHidden},  {"border", WorkcellPlace::kBorder},
      {"pillar", WorkcellPlace::kPillar},  {"beam", WorkcellPlace::kBeam},
      {"clutter", WorkcellPlace::kClutter}};
  for (const auto& [name, place] : names) {
    if (n == name) return place;
  }
  throw OptionError("--place " + n +
                    ": expected open, wall, shelf, machine-top, hidden, border, pillar, beam or "
                    "clutter");
}

const char* to_string(WorkcellPlace p) {
  switch (p) {
    case WorkcellPlace::kOpen:
      return "open floor";
    case WorkcellPlace::kWall:
      return "before a wall";
    case WorkcellPlace::kShelf:
      return "before a shelf";
    case WorkcellPlace::kMachineTop:
      return "beside a machine top";
    case WorkcellPlace::kHidden:
      return "partly hidden";
    case WorkcellPlace::kBorder:
      return "cut by the border";
    case WorkcellPlace::kPillar:
      return "by a pillar";
    case WorkcellPlace::kBeam:
      return "by a beam";
    case WorkcellPlace::kClutter:
      return "beside clutter";
  }
  return "?";
}

WorkcellDomainSpec workcell_domain(WorkcellDomain domain) {
  WorkcellDomainSpec s;
  s.domain = domain;
  const cv::Size vga(640, 480), hd(1280, 720);
  if (domain == WorkcellDomain::kTrain) {
    s.identities = {0, 1};
    s.skin_tones = {1, 3, 5, 7, 9};
    s.textures = {0, 2, 4, 5};             // aloe, dogs, wood2 (data/faces/textures), blotchy noise
    s.poster_faces = {0, 2, 4, 6, 8, 10};  // dlib_01, 03, ... (never the skin-photo crops)
    // wide-base: the disparity ranges of large f B rigs (f B / 0.8 m: 176-256 disparities, as
    // TEST's ceiling rigs need 160-256) with TRAIN's own focal lengths and baselines wider than
    // any TEST rig's, so no TEST focal length or baseline is used here (issue 11).
    s.mountings = {{"low-level", 1.2, 1.8, 0, 20, 400, 550, 0.06, 0.10, vga},
                   {"high-steep", 2.6, 3.2, 35, 50, 650, 800, 0.12, 0.16, hd},
                   {"wide-base", 2.8, 3.4, 50, 65, 650, 800, 0.21, 0.26, hd}};
    s.lightings = {{"overhead", {0.2, -0.3, 1.0}, 0.65, 0.8, 0.9, 1.1},
                   {"side-bright", {1.0, -0.2, 0.3}, 0.45, 0.6, 1.2, 1.4}};
    s.places = {WorkcellPlace::kOpen, WorkcellPlace::kWall, WorkcellPlace::kMachineTop};
  } else {
    s.identities = {2, 3};
    s.skin_tones = {2, 4, 6, 8, 10};
    s.textures = {1, 3, 6, 7};  // cones, reindeer, grating, white wall
    s.poster_faces = {1, 3, 5, 7, 9};
    s.mountings = {{"mid", 1.8, 2.6, 15, 35, 550, 650, 0.10, 0.12, vga},
                   {"ceiling", 3.0, 3.5, 45, 60, 800, 1000, 0.16, 0.20, hd}};
    s.lightings = {{"frontal-dim", {0.0, -1.0, 0.5}, 0.55, 0.7, 0.55, 0.75},
                   {"back-side", {-0.7, 0.6, 0.5}, 0.5, 0.65, 0.9, 1.1}};
    s.places = {WorkcellPlace::kOpen, WorkcellPlace::kShelf, WorkcellPlace::kHidden,
                WorkcellPlace::kBorder};
  }
  return s;
}

void WorkcellSceneOptions::validate() const {
  require_option(min_people >= 1 && max_people <= 6 && min_people <= max_people, "min_people",
                 std::to_string(min_people) + ".." + std::to_string(max_people),
                 "1 <= min <= max <= 6");
  require_option(min_head_depth_m > 0.3 && min_head_depth_m < max_head_depth_m, "min_head_depth_m",
                 std::to_string(min_head_depth_m) + ".." + std::to_string(max_head_depth_m),
                 "0.3 < min < max");
  require_option(child_probability >= 0 && child_probability <= 1, "child_probability",
                 std::to_string(child_probability), "0..1");
  require_option(poster_probability >= 0 && poster_probability <= 1, "poster_probability",
                 std::to_string(poster_probability), "0..1");
}

WorkcellScene random_workcell_scene(const WorkcellDomainSpec& spec, int k, std::uint64_t seed,
                                    const SyntheticTextures& tex, const HeadLibrary& heads,
                                    const WorkcellSceneOptions& wo) {
  wo.validate();
  if (tex.surfaces.size() < 8) {
    throw Error("random_workcell_scene: the textures need add_procedural_textures");
  }
  WorkcellScene ws;
  // The domain enters the stream too: the same seed in TRAIN and TEST draws unrelated scenes.
  const std::uint64_t salt = spec.domain == WorkcellDomain::kTest ? 0x7E57D0A1ull : 0x7EA1ull;
  Draw d{std::mt19937_64(seed * 0x9E3779B97F4A7C15ull + static_cast<std::uint64_t>(k) + salt)};
  SyntheticSceneOptions& o = ws.options;
  o.seed = seed;
  o.threads = wo.threads;
  draw_camera(spec, k, d, ws);
  const int n = d.pick(wo.min_people, wo.max_people);
  std::vector<cv::Point2d> taken;
  for (int i = 0; i < n; ++i) {
    WorkcellPersonInfo info;
    SyntheticPerson p = draw_person(spec, wo, d, info);
    if (!place_person(p, info, wo, d, taken, o)) continue;
    p.head_mesh = static_cast<int>(o.head_meshes.size());
    o.head_meshes.push_back(draw_head(spec, heads, d));
    cv::Point2d xy = p.floor_xy_m;
    double head_z = p.height_m * head_height_share(p.pose);
    if (info.place == WorkcellPlace::kPillar || info.place == WorkcellPlace::kBeam) {
      // These two are placed against the head itself (a bent or crouching head is not above the
      // feet): where the renderer puts it.
      render::SceneParts parts;
      render::add_person(p, 0, o, tex, parts);
      const cv::Vec3d head = parts.heads.at(0).center;
      xy = {head[0], head[1]};
      head_z = head[2];
    }
    const cv::Point2d dir = xy * (1.0 / std::max(1e-6, cv::norm(xy)));
    add_place(info.place, xy, dir, head_z, spec, d, o);
    o.people.push_back(p);
    ws.info.push_back(info);
  }
  if (d.uni(0, 1) < wo.poster_probability) add_poster(spec, d, o);
  return ws;
}

}  // namespace headloc
