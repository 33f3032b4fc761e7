// People of the synthetic scenes: the classic body (the original generator's), articulated bodies
// in workcell poses, ellipsoid or mesh heads, hair, caps and hard hats.
//
// Person frame: x lateral, y forward (towards where the person faces), z up, origin on the floor
// between the feet; world = floor_xy + Rz(alpha) local, alpha turning +y towards the camera's
// foot plus the person's yaw.
#include <algorithm>
#include <array>
#include <cmath>

#include "headloc/core/error.h"
#include "people_internal.h"

namespace headloc::render {
namespace {

cv::Vec3f skin_colour_of(const cv::Mat& face) {
  const cv::Rect centre(face.cols * 3 / 10, face.rows * 4 / 10, face.cols * 4 / 10,
                        face.rows * 3 / 10);
  const cv::Scalar m = cv::mean(face(centre));
  return {static_cast<float>(m[0]), static_cast<float>(m[1]), static_cast<float>(m[2])};
}

cv::Vec3f to_f(cv::Vec3b c) { return {float(c[0]), float(c[1]), float(c[2])}; }

// A deterministic value in [-1, 1] per (seed, i): the albedo's fine variation.
float hash_unit(std::uint64_t seed, std::uint64_t i) {
  std::uint64_t x =
      seed * 0x9E3779B97F4A7C15ull + i * 0xBF58476D1CE4E5B9ull + 0x94D049BB133111EBull;
  x ^= x >> 31;
  x *= 0xD6E9B11A4D2B3F35ull;
  x ^= x >> 29;
  return static_cast<float>(static_cast<double>(x >> 11) / 9007199254740992.0 * 2.0 - 1.0);
}

// Hair on the top, the upper sides and the back of the skull (head frame normalised by the skull
// half extents): the face, the ears' level at the front and the neck stay skin.
bool is_hair(const cv::Vec3f& v, const cv::Vec3d& half) {
  const double y = static_cast<double>(v[1]) / half[1], z = static_cast<double>(v[2]) / half[2];
  if (z > 0.62) return true;                // crown
  if (y < 0.15 && z > 0.2) return true;     // temples and upper back
  if (y < -0.35 && z > -0.55) return true;  // back of the head down to the nape
  return false;
}

// Skin and hair albedo per vertex of a mesh head, with a fine per-vertex variation (pores,
// strands) that gives stereo matching something to hold on to, as real skin does.
std::vector<cv::Vec3f> head_albedo(const HeadMesh& m, const SyntheticPerson& p, cv::Vec3f skin) {
  std::vector<cv::Vec3f> out(m.vertices.size());
  const cv::Vec3f hair = to_f(p.hair_bgr);
  const float neck_z = static_cast<float>(m.crown_z - m.head_height_m);
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    const bool h = p.hair && m.vertices[i][2] > neck_z && is_hair(m.vertices[i], m.skull_half);
    const float r = hash_unit(p.albedo_seed, i);
    out[i] = h ? hair * (1.f + 0.35f * r) : skin * (1.f + 0.07f * r);
  }
  return out;
}

// A dome (the upper half of an ellipsoid from base_z up to crown + gap) with a brim: the cap's
// visor in front, the hard hat's all round. Head frame, metres (before the person's scale).
std::shared_ptr<HeadMesh> make_headwear(const HeadMesh& head, SyntheticHeadwear kind) {
  const bool hat = kind == SyntheticHeadwear::kHardHat;
  const double gap = hat ? 0.025 : 0.008;
  const double base_z = head.crown_z - (hat ? 0.085 : 0.095);
  const double ax = head.skull_half[0] + gap, ay = head.skull_half[1] * 0.92 + gap;
  const double az = head.crown_z + gap - base_z, cy = -0.01;
  constexpr int kEl = 8, kAz = 32;
  auto mesh = std::make_shared<HeadMesh>();
  for (int i = 0; i <= kEl; ++i) {
    for (int j = 0; j < kAz; ++j) {
      const double el = i * kPi / 2 / kEl, a = j * 2 * kPi / kAz;
      mesh->vertices.emplace_back(ax * std::cos(el) * std::cos(a),
                                  cy + ay * std::cos(el) * std::sin(a), base_z + az * std::sin(el));
    }
  }
  for (int i = 0; i < kEl; ++i) {
    for (int j = 0; j < kAz; ++j) {
      const int a = i * kAz + j, b = i * kAz + (j + 1) % kAz, c = a + kAz, d = b + kAz;
      mesh->triangles.emplace_back(a, b, d);
      mesh->triangles.emplace_back(a, d, c);
    }
  }
  // Brim: a ring of outer vertices around the base (the visor only where the face is, +y).
  const int ring = static_cast<int>(mesh->vertices.size());
  for (int j = 0; j < kAz; ++j) {
    const double a = j * 2 * kPi / kAz, front = std::max(0.0, std::sin(a));
    const double w = hat ? 0.03 + 0.03 * front : (front > 0.45 ? 0.075 * front : 0.0);
    mesh->vertices.emplace_back((ax + w) * std::cos(a), cy + (ay + w) * std::sin(a),
                                base_z - (hat ? 0.01 : 0.0));
  }
  for (int j = 0; j < kAz; ++j) {
    const int a = j, b = (j + 1) % kAz;
    mesh->triangles.emplace_back(a, b, ring + b);
    mesh->triangles.emplace_back(a, ring + b, ring + a);
  }
  mesh->head_height_m = head.head_height_m;
  mesh->crown_z = head.crown_z + gap;
  mesh->skull_half = head.skull_half;
  return mesh;
}

}  // namespace

PersonFrame person_frame(const SyntheticPerson& p) {
  const double alpha = facing_alpha(p.floor_xy_m, p.yaw_rad);
  return {p.floor_xy_m, alpha, rot_z(alpha)};
}

double facing_alpha(cv::Point2d xy, double yaw) {
  const double phi = std::atan2(-xy.y, -xy.x) + yaw;
  return phi - kPi / 2;
}

cv::Vec3f person_skin(const SyntheticPerson& p, const SyntheticTextures& tex) {
  if (p.skin_bgr != cv::Vec3b(0, 0, 0)) return to_f(p.skin_bgr);
  return skin_colour_of(tex.heads[static_cast<size_t>(p.face_index) % tex.heads.size()]);
}

void add_head(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
              const SyntheticTextures& tex, const HeadPose& pose, SceneParts& parts) {
  const PersonFrame fr = person_frame(p);
  const cv::Vec3d center = fr.world(pose.center_local);
  // Yaw about the body's vertical, pitch about the turned lateral axis, roll about the face's
  // forward axis (Ry: +roll moves the crown towards local +x, the person's right).
  const double cr = std::cos(p.head_roll_rad), sr = std::sin(p.head_roll_rad);
  const cv::Matx33d roll(cr, 0, sr, 0, 1, 0, -sr, 0, cr);
  const cv::Matx33d rot = fr.rot * rot_z(p.head_yaw_rad) * rot_pitch_forward(pose.pitch) * roll;
  HeadPlacement hp;
  hp.person = index;
  hp.center = center;
  if (p.head_mesh < 0) {
    Primitive head = make_prim_rot(Shape::kEllipsoid, center, rot,
                                   {p.head_width_m / 2, p.head_depth_m / 2, p.head_height_m / 2},
                                   make_label(SyntheticLabel::kHead, index));
    head.material = Material::kFace;
    head.image = &tex.heads[static_cast<size_t>(p.face_index) % tex.heads.size()];
    head.tint = to_f(p.hair_bgr);
    hp.prim = static_cast<int>(parts.prims.size());
    parts.prims.push_back(head);
    parts.heads.push_back(hp);
    return;
  }
  const auto& mesh = o.head_meshes[static_cast<size_t>(p.head_mesh)];
  MeshInstance inst;
  inst.mesh = mesh;
  inst.rot = rot;
  inst.origin = center;
  inst.scale = p.head_height_m / mesh->head_height_m;
  inst.albedo = head_albedo(*mesh, p, person_skin(p, tex));
  inst.use_texture = mesh->textured();
  inst.label = make_label(SyntheticLabel::kHead, index);
  inst.neck_label = make_label(SyntheticLabel::kNeck, index);
  inst.neck_z = static_cast<float>(mesh->crown_z - mesh->head_height_m);
  inst.person = index;
  hp.meshes.push_back(static_cast<int>(parts.meshes.size()));
  parts.meshes.push_back(inst);
  if (p.headwear != SyntheticHeadwear::kNone) {
    MeshInstance hat = inst;
    hat.mesh = make_headwear(*mesh, p.headwear);
    const cv::Vec3f c = to_f(p.headwear_bgr);
    hat.albedo.assign(hat.mesh->vertices.size(), c);
    for (size_t i = 0; i < hat.albedo.size(); ++i) {
      hat.albedo[i] *= 1.f + 0.04f * hash_unit(p.albedo_seed + 7, i);
    }
    hat.use_texture = false;
    hat.neck_z = -1e9f;
    hp.meshes.push_back(static_cast<int>(parts.meshes.size()));
    parts.meshes.push_back(hat);
  }
  parts.heads.push_back(hp);
}

void add_person(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                const SyntheticTextures& tex, SceneParts& parts) {
  if (p.pose == SyntheticPose::kClassic) {
    add_classic_body(p, index, o, tex, parts);
  } else {
    add_posed_body(p, index, o, tex, parts);
  }
}

}  // namespace headloc::render
