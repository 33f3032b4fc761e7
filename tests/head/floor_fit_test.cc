#include "headloc/head/floor_fit.h"

#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

const Rig kRig = make_rectified_rig({640, 480}, 480, {319.5, 239.5}, 0.12);
constexpr float kInf = std::numeric_limits<float>::infinity();

// A floor 2.4 m under a camera pitched down by `pitch`: n = (0, -cos, -sin), d = 2.4.
cv::Vec4d pitched_floor(double pitch, double height = 2.4) {
  return {0, -std::cos(pitch), -std::sin(pitch), height};
}

// The disparity of a plane (where it is in front of the camera and nearer than max_z), +inf
// elsewhere; noise_px of Gaussian noise.
cv::Mat plane_disparity(const cv::Vec4d& p, double max_z = 12, double noise_px = 0.0,
                        cv::Rect where = cv::Rect(0, 0, 640, 480)) {
  const double f = kRig.focal_px(), cx = kRig.principal_point().x, cy = kRig.principal_point().y;
  const double fb = f * kRig.baseline_m();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, noise_px);
  cv::Mat d(480, 640, CV_32FC1, cv::Scalar(kInf));
  for (int v = where.y; v < where.br().y; ++v) {
    for (int u = where.x; u < where.br().x; ++u) {
      const double along = p[0] * (u - cx) / f + p[1] * (v - cy) / f + p[2];
      const double z = along < 0 ? -p[3] / along : -1;
      if (z > 0.2 && z < max_z) d.at<float>(v, u) = static_cast<float>(fb / z + noise(rng));
    }
  }
  return d;
}

TEST(FloorFit, RecoversAPitchedFloor) {
  const cv::Vec4d truth = pitched_floor(0.35);
  const FloorFit fit = fit_floor(kRig, plane_disparity(truth, 12, 0.05));
  ASSERT_TRUE(fit.plane) << fit.refused;
  EXPECT_EQ(fit.refused, "");
  constexpr double kNormalTol = 0.005, kOffsetTolM = 0.03;
  const cv::Vec4d& p = *fit.plane;
  EXPECT_GT(p[0] * truth[0] + p[1] * truth[1] + p[2] * truth[2], 1 - kNormalTol);
  EXPECT_NEAR(p[3], truth[3], kOffsetTolM);
  EXPECT_NEAR(fit.tilt_rad, 0.35, 0.02);
  EXPECT_GT(fit.area_m2, 10.0);
  EXPECT_LT(fit.below_share, 0.01);
  EXPECT_EQ(fit_floor_plane(kRig, plane_disparity(truth, 12, 0.05)).has_value(), true);
}

TEST(FloorFit, RecoversTheRenderedFloor) {
  const SyntheticTextures tex =
      load_synthetic_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
  SyntheticSceneOptions o;
  SyntheticPerson p;
  p.floor_xy_m = {0.3, 2.6};
  o.people.push_back(p);
  const SyntheticScene s = render_scene(o, tex);
  const FloorFit fit = fit_floor(s.rig, s.disparity);
  ASSERT_TRUE(fit.plane) << fit.refused;
  const cv::Vec4d truth = *s.rig.floor_plane;
  const cv::Vec4d& q = *fit.plane;
  EXPECT_GT(q[0] * truth[0] + q[1] * truth[1] + q[2] * truth[2], 1.0 - 0.02);
  EXPECT_NEAR(q[3], truth[3], 0.03);
}

TEST(FloorFit, RefusesWhatItCannotSee) {
  const cv::Vec4d floor = pitched_floor(0.35);
  // Nothing measured.
  const cv::Mat empty(480, 640, CV_32FC1, cv::Scalar(kInf));
  FloorFit fit = fit_floor(kRig, empty);
  EXPECT_FALSE(fit.plane);
  EXPECT_NE(fit.refused.find("too few"), std::string::npos) << fit.refused;
  // A level patch about 0.6 x 0.6 m (a box top, 80 sampled points) and nothing else: too small.
  const cv::Mat patch = plane_disparity(floor, 12, 0.0, cv::Rect(280, 400, 80, 64));
  fit = fit_floor(kRig, patch);
  EXPECT_FALSE(fit.plane);
  EXPECT_NE(fit.refused.find("too small"), std::string::npos) << fit.refused;
  // The same patch with its inliers accepted as an area: the refusal is the area, not the count.
  FloorFitOptions no_area;
  no_area.min_area_m2 = 0;
  no_area.min_inliers = 3;
  EXPECT_TRUE(fit_floor(kRig, patch, no_area).plane);
  // A level plane 0.5 m under the camera (a machine top under it): not below by a mounting height.
  fit = fit_floor(kRig, plane_disparity(pitched_floor(0.35, 0.5), 12));
  EXPECT_FALSE(fit.plane);
  EXPECT_NE(fit.refused.find("m above it"), std::string::npos) << fit.refused;
  // The rig says the camera is 3.0 m high: a floor 2.4 m under it is not the rig's floor.
  Rig high = kRig;
  high.camera_height = 3.0;
  fit = fit_floor(high, plane_disparity(floor, 12));
  EXPECT_FALSE(fit.plane);
  EXPECT_NE(fit.refused.find("the rig says"), std::string::npos) << fit.refused;
  // A camera pitched 1.35 rad (77 degrees, beyond the expected 0..1.2): no admissible sample.
  fit = fit_floor(kRig, plane_disparity(pitched_floor(1.35), 12));
  EXPECT_FALSE(fit.plane);
  EXPECT_NE(fit.refused.find("too few inliers"), std::string::npos) << fit.refused;
  // A pitch of 0.35 rad where at least 0.5 is expected.
  FloorFitOptions steep;
  steep.min_tilt_rad = 0.5;
  EXPECT_FALSE(fit_floor(kRig, plane_disparity(floor, 12), steep).plane);
}

// A plane with measured surface well under it is not the floor: rows up to 380 show a level
// plane 1.5 m under the camera (more points, so RANSAC takes it), rows below show the floor 2.4 m
// under it, 0.9 m lower: "not the lowest surface". The floor alone is accepted.
TEST(FloorFit, RefusesAPlaneWithSurfaceUnderIt) {
  cv::Mat d = plane_disparity(pitched_floor(0.35, 1.5), 12, 0.0, cv::Rect(0, 0, 640, 380));
  const cv::Mat floor =
      plane_disparity(pitched_floor(0.35, 2.4), 12, 0.0, cv::Rect(0, 380, 640, 100));
  floor(cv::Rect(0, 380, 640, 100)).copyTo(d(cv::Rect(0, 380, 640, 100)));
  const FloorFit fit = fit_floor(kRig, d);
  EXPECT_FALSE(fit.plane);
  EXPECT_GT(fit.below_share, 0.1);
  EXPECT_NE(fit.refused.find("not the lowest surface"), std::string::npos) << fit.refused;
  const FloorFit alone = fit_floor(kRig, floor);
  ASSERT_TRUE(alone.plane) << alone.refused;
  EXPECT_NEAR((*alone.plane)[3], 2.4, 0.03);
}

// The validity mask: interpolated pixels are not sampled.
TEST(FloorFit, SamplesOnlyMeasuredPixels) {
  const cv::Mat d = plane_disparity(pitched_floor(0.35), 12);
  const cv::Mat none = cv::Mat::zeros(480, 640, CV_8UC1);
  const FloorFit fit = fit_floor(kRig, d, {}, none);
  EXPECT_FALSE(fit.plane);
  EXPECT_EQ(fit.points, 0);
  cv::Mat half = cv::Mat::zeros(480, 640, CV_8UC1);
  half(cv::Rect(0, 0, 320, 480)).setTo(255);
  const FloorFit left = fit_floor(kRig, d, {}, half);
  const FloorFit all = fit_floor(kRig, d);
  ASSERT_TRUE(left.plane) << left.refused;
  EXPECT_LT(left.points, all.points * 6 / 10);
  EXPECT_GT(left.points, all.points * 4 / 10);
}

TEST(FloorFitOptions, ValidateNamesTheField) {
  FloorFitOptions o;
  EXPECT_NO_THROW(o.validate());
  o.max_tilt_rad = 2;
  try {
    o.validate();
    FAIL() << "expected OptionError";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("max_tilt_rad"), std::string::npos) << e.what();
  }
  o = FloorFitOptions{};
  o.min_area_m2 = -1;
  EXPECT_THROW(o.validate(), OptionError);
  o = FloorFitOptions{};
  o.below_margin_m = 0.01;
  EXPECT_THROW(o.validate(), OptionError);
}

}  // namespace
}  // namespace headloc
