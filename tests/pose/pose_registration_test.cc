// The model-based registration (pose_registration.h): the angle convention round-trips and
// agrees with the renderer's; the distance field matches its brute-force reference; a rendered
// head's points (exact depth) pull a start 15 deg off in yaw back to the truth; bad input.
// (Renders a few views: labelled no_asan with the other pose tests.)
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "../common/rendered_scenes.h"
#include "headloc/core/error.h"
#include "headloc/pose/pose_registration.h"
#include "headloc/testing/head_mesh.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace headloc {
namespace {

using testing_scenes::bundled_heads;
using testing_scenes::workcell_textures;

namespace fs = std::filesystem;

const HeadSurface& mean_surface() {
  static const HeadSurface s =
      head_surface_from_mesh(bundled_heads().neutral->vertices, bundled_heads().neutral->triangles);
  return s;
}

TEST(PoseRegistration, AnglesRoundTripThroughTheCameraRotation) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> yaw(-90, 90), pitch(-45, 45), roll(-30, 30);
  std::uniform_real_distribution<double> x(-1, 1), z(0.7, 4);
  for (int i = 0; i < 200; ++i) {
    const cv::Vec3d c(x(rng), 0.3 * x(rng), z(rng)), a(yaw(rng), pitch(rng), roll(rng));
    const cv::Matx33d r = pose_rotation_in_camera(c, a);
    EXPECT_LT(cv::norm(r * r.t() - cv::Matx33d::eye()), 1e-9);
    EXPECT_NEAR(cv::determinant(r), 1.0, 1e-9);
    const cv::Vec3d b = pose_angles_from_rotation(c, r);
    EXPECT_LT(cv::norm(a - b), 1e-6) << a << " -> " << b;
  }
  // A head straight ahead at yaw 0 faces the camera (its forward axis is camera -z); +yaw turns
  // the face towards the camera's +x; +pitch looks up (camera -y).
  const cv::Vec3d c(0, 0, 2);
  const cv::Vec3d fwd0 = pose_rotation_in_camera(c, {0, 0, 0}) * cv::Vec3d(0, 1, 0);
  EXPECT_LT(cv::norm(fwd0 - cv::Vec3d(0, 0, -1)), 1e-12);
  EXPECT_GT((pose_rotation_in_camera(c, {30, 0, 0}) * cv::Vec3d(0, 1, 0))[0], 0.4);
  EXPECT_LT((pose_rotation_in_camera(c, {0, 30, 0}) * cv::Vec3d(0, 1, 0))[1], -0.4);
}

TEST(PoseRegistration, DistanceFieldMatchesTheReferenceNearTheSurface) {
  const HeadSurface& s = mean_surface();
  ASSERT_GT(s.points.size(), 1000u);
  const double band = 0.03;
  const HeadDistanceField field(s, 0.004, band);
  std::mt19937 rng(5);
  std::uniform_int_distribution<size_t> pick(0, s.points.size() - 1);
  std::uniform_real_distribution<double> off(-0.005, 0.005);
  int outward = 0;
  const int n = 300;
  double worst = 0;
  for (int i = 0; i < n; ++i) {
    const size_t k = pick(rng);
    const cv::Vec3d normal(s.normals[k]);
    const cv::Vec3d p = cv::Vec3d(s.points[k]) + off(rng) * normal;
    cv::Vec3d g;
    const double d = field.distance(p, &g);
    worst = std::max(worst, std::abs(d - head_surface_distance_reference(s, p, band)));
    // The gradient is the interpolant's: central differences agree.
    cv::Vec3d fd;
    for (int a = 0; a < 3; ++a) {
      cv::Vec3d e(0, 0, 0);
      e[a] = 1e-5;
      fd[a] = (field.distance(p + e) - field.distance(p - e)) / 2e-5;
    }
    EXPECT_LT(cv::norm(fd - g), 0.05);
    // Near the surface it points outwards along the normal (not everywhere: at the ears and
    // other thin or folded parts neighbouring cells see different parts of the surface).
    outward += g.dot(normal) > 0.5 ? 1 : 0;
  }
  EXPECT_LT(worst, 0.003);  // under a voxel: the trilinear interpolation of the cells' planes
  EXPECT_GT(outward, 0.8 * n);
  // Far outside: the band, no gradient.
  cv::Vec3d g;
  EXPECT_DOUBLE_EQ(field.distance({1, 1, 1}, &g), band);
  EXPECT_EQ(g, cv::Vec3d(0, 0, 0));
}

// Views of a held-back identity at about 1 m, exact depth (the renderer's disparity).
std::vector<PoseView> near_views(int n) {
  PoseSceneOptions o;
  o.sensor_effects = false;
  o.min_depth_m = 0.9;
  o.max_depth_m = 1.2;
  o.max_pitch_deg = 20;
  o.max_roll_deg = 10;
  o.max_yaw_deg = 60;
  o.headwear_probability = 0;
  o.center_error_m = 0;
  std::vector<PoseView> v;
  v.reserve(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i)
    v.push_back(render_pose_view(bundled_heads(), {2}, i, 0, 11, workcell_textures(), o));
  return v;
}

TEST(PoseRegistration, RecoversARenderedHeadsYawFromAStartFifteenDegreesOff) {
  const HeadDistanceField field(mean_surface(), 0.004, 0.04);
  PoseRegistrationOptions ro;
  ro.coarse_tukey_m = 0.03;
  double start_err = 0, end_err = 0;
  int n = 0;
  for (const PoseView& v : near_views(6)) {
    const PoseCamera cam = PoseCamera::from_rig(v.scene.rig);
    const double sign = n % 2 == 0 ? 1 : -1;
    const cv::Vec3d start = v.angles_deg + cv::Vec3d(15 * sign, 0, 0);
    const auto r = register_head_pose(v.scene.disparity, {}, cam, v.center_true, start, field, ro);
    ASSERT_TRUE(r.has_value());
    EXPECT_GT(r->points, 100);
    start_err += std::abs(start[0] - v.angles_deg[0]);
    end_err += std::abs(r->angles_deg[0] - v.angles_deg[0]);
    EXPECT_LT(cv::norm(r->center_left - v.center_true), 0.03);
    ++n;
  }
  EXPECT_NEAR(start_err / n, 15.0, 1e-9);
  EXPECT_LT(end_err / n, 6.0) << "mean |yaw error| after registration";
}

TEST(PoseRegistration, TooFewPointsGiveNothingAndBadInputThrows) {
  const HeadDistanceField field(mean_surface(), 0.005, 0.03);
  PoseCamera cam;
  cv::Mat disp(240, 320, CV_32FC1, cv::Scalar(std::numeric_limits<double>::infinity()));
  const cv::Vec3d c(0, 0, 1);
  EXPECT_FALSE(register_head_pose(disp, {}, cam, c, {0, 0, 0}, field, {}).has_value());
  EXPECT_THROW(register_head_pose(cv::Mat(240, 320, CV_8UC1), {}, cam, c, {}, field, {}), Error);
  EXPECT_THROW(register_head_pose(disp, cv::Mat(10, 10, CV_8UC1), cam, c, {}, field, {}), Error);
  EXPECT_THROW(register_head_pose(disp, {}, cam, c, {}, HeadDistanceField(), {}), Error);
  PoseRegistrationOptions bad;
  bad.tukey_m = 0;
  EXPECT_THROW(register_head_pose(disp, {}, cam, c, {}, field, bad), OptionError);
  EXPECT_THROW(HeadDistanceField(HeadSurface{}, 0.005, 0.03), Error);
  EXPECT_THROW(HeadDistanceField(mean_surface(), 0.5, 0.03), OptionError);
  EXPECT_THROW(head_surface_from_mesh({cv::Vec3f(0, 0, 0)}, {cv::Vec3i(0, 1, 2)}), Error);
}

}  // namespace
}  // namespace headloc
