// Bodies: the classic column body and articulated bodies (cylinders between joints, boxes) in
// workcell poses. Proportions are fractions of the stature S (adult anthropometry, rounded):
// hip joint 0.53 S above the floor (thigh 0.245 S, shin 0.285 S), hip to shoulder 0.30 S,
// shoulder to chin 0.04 S, upper arm 0.17 S, forearm and hand 0.20 S; widths scale with S / 1.75.
#include <algorithm>
#include <array>
#include <cmath>

#include "people_internal.h"

namespace headloc::render {
namespace {

struct Clothes {
  const cv::Mat* image;
  cv::Vec3f tint, leg_tint;
  cv::Vec3d offset;
};

Clothes clothes_of(const SyntheticPerson& p, int index, const SyntheticTextures& tex) {
  const cv::Mat& cloth = tex.surfaces[static_cast<size_t>(p.clothes_index) % tex.surfaces.size()];
  const cv::Vec3f tint(p.clothes_tint[0] / 255.f, p.clothes_tint[1] / 255.f,
                       p.clothes_tint[2] / 255.f);
  return {&cloth, tint, tint * 0.55f, cv::Vec3d(0.37 * index, 0.11 * index, 0.0)};
}

// Joints of an articulated body, person frame.
struct Skeleton {
  cv::Vec3d hip;                          // pelvis centre
  double torso_pitch = 0.0;               // forward lean of the torso
  double head_pitch = 0.0;                // of the head (before the person's head_pitch_rad)
  std::array<cv::Vec3d, 2> knee, ankle;   // legs at -x, +x
  std::array<cv::Vec3d, 2> elbow, wrist;  // arms at -x, +x
  bool stool = false, carried_box = false;
};

cv::Vec3d dir_yz(double angle) { return {0, std::sin(angle), -std::cos(angle)}; }  // 0 = down

// Legs from hip joints by thigh and shin angles (0 = straight down, + = forward).
void set_legs(Skeleton& k, double S, std::array<double, 2> thigh, std::array<double, 2> shin) {
  for (size_t i = 0; i < 2; ++i) {
    const cv::Vec3d hip_joint = k.hip + cv::Vec3d(i == 0 ? -0.05 * S : 0.05 * S, 0, 0);
    k.knee[i] = hip_joint + 0.245 * S * dir_yz(thigh[i]);
    k.ankle[i] = k.knee[i] + 0.285 * S * dir_yz(shin[i]);
  }
}

// The pelvis height that puts the lower ankle 4 cm above the floor (legs first set at hip z 0).
void stand_on_floor(Skeleton& k) {
  const double low = std::min(k.ankle[0][2], k.ankle[1][2]) - 0.04;
  for (cv::Vec3d* q : {&k.hip, &k.knee[0], &k.knee[1], &k.ankle[0], &k.ankle[1]}) (*q)[2] -= low;
}

cv::Vec3d torso_up(double pitch) { return {0, std::sin(pitch), std::cos(pitch)}; }

Skeleton skeleton_of(SyntheticPose pose, double S) {
  Skeleton k;
  const double ua = 0.17 * S, fa = 0.20 * S;
  switch (pose) {
    case SyntheticPose::kWalking:
      set_legs(k, S, {0.35, -0.3}, {0.1, -0.55});
      k.torso_pitch = 0.05;
      break;
    case SyntheticPose::kSitting:
      k.hip = {0, -0.05, 0.46 * std::min(1.0, S / 1.6) + 0.06};
      k.stool = true;
      set_legs(k, S, {kPi / 2, kPi / 2}, {0.0, 0.0});
      for (size_t i = 0; i < 2; ++i) k.ankle[i] = {k.knee[i][0], k.knee[i][1], 0.04};
      k.torso_pitch = 0.08;
      break;
    case SyntheticPose::kCrouching:
      set_legs(k, S, {1.45, 1.45}, {-0.6, -0.6});
      k.torso_pitch = 0.6;
      k.head_pitch = -0.25;
      break;
    case SyntheticPose::kKneeling:
      set_legs(k, S, {0.05, 0.05}, {-kPi / 2, -kPi / 2});
      k.torso_pitch = 0.1;
      break;
    case SyntheticPose::kBending:
      k.hip = {0, -0.08, 0};
      set_legs(k, S, {-0.08, -0.08}, {0.0, 0.0});
      k.torso_pitch = 1.05;
      k.head_pitch = -0.2;  // the face looks down and ahead, not at the feet
      break;
    default:
      set_legs(k, S, {0.0, 0.0}, {0.0, 0.0});
      k.torso_pitch = 0.0;
      break;
  }
  if (!k.stool) stand_on_floor(k);
  // Arms: hanging by default; poses move them.
  const cv::Vec3d shoulder = k.hip + 0.30 * S * torso_up(k.torso_pitch);
  for (size_t i = 0; i < 2; ++i) {
    const double sx = i == 0 ? -1.0 : 1.0;
    const cv::Vec3d sj = shoulder + cv::Vec3d(sx * 0.13 * S, 0, -0.03 * S);
    switch (pose) {
      case SyntheticPose::kWalking:
        k.elbow[i] = sj + ua * dir_yz(sx * 0.3);
        k.wrist[i] = k.elbow[i] + fa * dir_yz(sx * 0.45);
        break;
      case SyntheticPose::kReachingUp:
        k.elbow[i] = sj + cv::Vec3d(0, 0.05, ua);
        k.wrist[i] = k.elbow[i] + cv::Vec3d(-sx * 0.03, 0.03, fa);
        break;
      case SyntheticPose::kCarrying:
      case SyntheticPose::kSitting:
        k.elbow[i] = sj + ua * dir_yz(0.25);
        k.wrist[i] = k.elbow[i] + fa * dir_yz(1.35) + cv::Vec3d(-sx * 0.03, 0, 0);
        k.carried_box = pose == SyntheticPose::kCarrying;
        break;
      case SyntheticPose::kCrouching:
        k.elbow[i] = sj + ua * dir_yz(0.9);
        k.wrist[i] = k.elbow[i] + fa * dir_yz(0.4);
        break;
      default:
        k.elbow[i] = sj + ua * dir_yz(0.0);
        k.wrist[i] = k.elbow[i] + fa * dir_yz(0.08);
        break;
    }
  }
  return k;
}

void add_limb(const PersonFrame& fr, const cv::Vec3d& a, const cv::Vec3d& b, double r,
              std::uint16_t label, const Clothes& c, cv::Vec3f tint, SceneParts& parts) {
  parts.prims.push_back(
      tiled(make_limb(fr.world(a), fr.world(b), r, r, label), *c.image, tint, 0.5, c.offset));
}

}  // namespace

void add_classic_body(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                      const SyntheticTextures& tex, SceneParts& parts) {
  const PersonFrame fr = person_frame(p);
  const double a = fr.alpha;
  const auto at = [&](double lx, double ly, double z) { return fr.world({lx, ly, z}); };
  const Clothes cl = clothes_of(p, index, tex);
  const cv::Vec3f skin = person_skin(p, tex);
  const int i = index;
  const double hh = p.head_height_m;
  const double z_head = p.height_m - hh / 2;
  const double z_shoulder = p.height_m - hh - 0.07;
  add_head(p, index, o, tex, {{0, 0, z_head}, p.head_pitch_rad}, parts);
  auto& prims = parts.prims;
  const double neck_bottom = z_shoulder - 0.03, neck_top = z_head - 0.02;
  prims.push_back(solid(
      make_prim(Shape::kCylinder, at(0, -0.015, (neck_bottom + neck_top) / 2), a,
                {0.055, 0.055, (neck_top - neck_bottom) / 2}, make_label(SyntheticLabel::kNeck, i)),
      skin));
  const double hip = p.sitting ? 0.50 : 0.48 * p.height_m;
  const std::uint16_t body = make_label(SyntheticLabel::kBody, i);
  prims.push_back(tiled(make_prim(Shape::kCylinder, at(0, 0, (hip + z_shoulder) / 2), a,
                                  {0.19, 0.115, (z_shoulder - hip) / 2}, body),
                        *cl.image, cl.tint, 0.5, cl.offset));
  if (!p.sitting) {
    for (double lx : {-0.09, 0.09}) {
      prims.push_back(
          tiled(make_prim(Shape::kCylinder, at(lx, 0, hip / 2), a, {0.075, 0.08, hip / 2}, body),
                *cl.image, cl.leg_tint, 0.5, cl.offset));
    }
  } else {
    prims.push_back(tiled(make_prim(Shape::kBox, at(0, 0.2, 0.47), a, {0.17, 0.24, 0.07}, body),
                          *cl.image, cl.leg_tint, 0.5, cl.offset));
    for (double lx : {-0.09, 0.09}) {
      prims.push_back(
          tiled(make_prim(Shape::kCylinder, at(lx, 0.40, 0.22), a, {0.06, 0.06, 0.22}, body),
                *cl.image, cl.leg_tint, 0.5, cl.offset));
    }
    prims.push_back(solid(make_prim(Shape::kBox, at(0, -0.02, 0.2), a, {0.2, 0.2, 0.2},
                                    make_label(SyntheticLabel::kBox, 200 + i)),
                          {60, 60, 70}));
  }
  const double arm_len = 0.58;
  for (double lx : {-0.245, 0.245}) {
    prims.push_back(tiled(make_prim(Shape::kCylinder, at(lx, 0, z_shoulder - 0.02 - arm_len / 2), a,
                                    {0.045, 0.05, arm_len / 2}, body),
                          *cl.image, cl.tint, 0.5, cl.offset));
    prims.push_back(solid(make_prim(Shape::kEllipsoid, at(lx, 0, z_shoulder - arm_len - 0.07), a,
                                    {0.035, 0.025, 0.08}, make_label(SyntheticLabel::kHand, i)),
                          skin));
  }
}

void add_posed_body(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                    const SyntheticTextures& tex, SceneParts& parts) {
  const double S = p.height_m, k = S / 1.75;
  const PersonFrame fr = person_frame(p);
  Skeleton sk = skeleton_of(p.pose, S);
  if (sk.carried_box && p.carried_box_lift_m > 0) {  // held higher: hands and box go up
    for (size_t i = 0; i < 2; ++i) {
      sk.elbow[i][2] += 0.5 * p.carried_box_lift_m;
      sk.wrist[i][2] += p.carried_box_lift_m;
    }
  }
  const Clothes cl = clothes_of(p, index, tex);
  const cv::Vec3f skin = person_skin(p, tex);
  const std::uint16_t body = make_label(SyntheticLabel::kBody, index);
  const cv::Vec3d up = torso_up(sk.torso_pitch);
  const cv::Vec3d shoulder = sk.hip + 0.30 * S * up;
  // Torso: an elliptic cylinder along the spine.
  parts.prims.push_back(tiled(make_prim_rot(Shape::kCylinder, fr.world((sk.hip + shoulder) * 0.5),
                                            fr.rot * rot_pitch_forward(sk.torso_pitch),
                                            {0.18 * k, 0.11 * k, 0.15 * S}, body),
                              *cl.image, cl.tint, 0.5, cl.offset));
  for (size_t i = 0; i < 2; ++i) {
    const cv::Vec3d hip_joint = sk.hip + cv::Vec3d(i == 0 ? -0.09 * k : 0.09 * k, 0, 0);
    add_limb(fr, hip_joint, sk.knee[i], 0.075 * k, body, cl, cl.leg_tint, parts);
    add_limb(fr, sk.knee[i], sk.ankle[i], 0.06 * k, body, cl, cl.leg_tint, parts);
    const double sx = i == 0 ? -1.0 : 1.0;
    const cv::Vec3d sj = shoulder + cv::Vec3d(sx * 0.13 * S, 0, -0.03 * S);
    add_limb(fr, sj, sk.elbow[i], 0.048 * k, body, cl, cl.tint, parts);
    add_limb(fr, sk.elbow[i], sk.wrist[i], 0.04 * k, body, cl, cl.tint, parts);
    const cv::Vec3d hand = sk.wrist[i] + 0.5 * 0.07 * k * cv::normalize(sk.wrist[i] - sk.elbow[i]);
    parts.prims.push_back(solid(
        make_prim_rot(Shape::kEllipsoid, fr.world(hand),
                      fr.rot * rot_to_axis(sk.wrist[i] - sk.elbow[i]),
                      {0.03 * k, 0.025 * k, 0.07 * k}, make_label(SyntheticLabel::kHand, index)),
        skin));
  }
  if (sk.stool) {
    parts.prims.push_back(solid(
        make_prim(Shape::kBox, fr.world({0, -0.05, sk.hip[2] / 2 - 0.04}), fr.alpha,
                  {0.2, 0.2, sk.hip[2] / 2 - 0.04}, make_label(SyntheticLabel::kBox, 200 + index)),
        {60, 60, 70}));
  }
  if (sk.carried_box) {
    const cv::Vec3d c = (sk.wrist[0] + sk.wrist[1]) * 0.5 + cv::Vec3d(0, 0.02, 0.1);
    parts.prims.push_back(
        tiled(make_prim(Shape::kBox, fr.world(c), fr.alpha,
                        {0.5 * std::abs(sk.wrist[1][0] - sk.wrist[0][0]) - 0.04, 0.15, 0.14},
                        make_label(SyntheticLabel::kBox, 230 + index)),
              *cl.image, {0.55f, 0.7f, 0.85f}, 0.6, cl.offset));
  }
  // Neck (inside a mesh head's own neck) and head.
  const double head_pitch = sk.torso_pitch * 0.6 + sk.head_pitch + p.head_pitch_rad;
  const cv::Vec3d chin = shoulder + 0.04 * S * up;
  const cv::Vec3d head_up = torso_up(head_pitch);
  const cv::Vec3d head_fwd(0, std::cos(head_pitch), -std::sin(head_pitch));
  const cv::Vec3d center = chin + 0.5 * p.head_height_m * head_up + 0.012 * head_fwd;
  parts.prims.push_back(
      solid(make_limb(fr.world(shoulder - 0.03 * up), fr.world(chin + 0.03 * up), 0.05 * k,
                      0.05 * k, make_label(SyntheticLabel::kNeck, index)),
            skin));
  add_head(p, index, o, tex, {center, head_pitch}, parts);
}

}  // namespace headloc::render
