#include "headloc/testing/synthetic_scene.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {
namespace {

const std::filesystem::path kFaces = std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces";

const SyntheticTextures& textures() {
  static const SyntheticTextures t = load_synthetic_textures(kFaces);
  return t;
}

SyntheticSceneOptions one_person_scene() {
  SyntheticSceneOptions o;
  SyntheticPerson p;
  p.floor_xy_m = {0.2, 3.0};
  o.people.push_back(p);
  SyntheticPoster poster;
  poster.floor_xy_m = {-1.0, 3.5};
  o.posters.push_back(poster);
  o.boxes.push_back(SyntheticBox{});
  return o;
}

// The same scene at 320x240 (half focal): cheaper where the size does not matter.
SyntheticSceneOptions small(SyntheticSceneOptions o) {
  o.image_size = {320, 240};
  o.focal_px /= 2;
  return o;
}

TEST(SyntheticScene, RendersConsistentPairWithGroundTruth) {
  const SyntheticScene s = render_scene(one_person_scene(), textures());
  ASSERT_EQ(s.left.size(), cv::Size(640, 480));
  EXPECT_EQ(s.left.type(), CV_8UC3);
  EXPECT_EQ(s.right.size(), s.left.size());
  ASSERT_EQ(s.heads.size(), 1u);
  const SyntheticHead& h = s.heads[0];
  EXPECT_TRUE(h.in_image);
  EXPECT_GT(h.visible_fraction, 0.95) << h;
  // The head centre reprojects into the centre of its box.
  const double f = s.rig.focal_px();
  const cv::Point2d c = s.rig.principal_point();
  const double u = c.x + f * h.center_left[0] / h.center_left[2];
  const double v = c.y + f * h.center_left[1] / h.center_left[2];
  constexpr double kBoxCentreTolPx = 2.0;
  EXPECT_NEAR(u, h.box_left.x + h.box_left.width / 2.0, kBoxCentreTolPx) << h;
  EXPECT_NEAR(v, h.box_left.y + h.box_left.height / 2.0, kBoxCentreTolPx) << h;
  // Head width 0.18 m at its depth.
  constexpr double kWidthTolPx = 3.0;
  EXPECT_NEAR(h.box_left.width, f * 0.18 / h.center_left[2], kWidthTolPx) << h;
  ASSERT_EQ(s.posters.size(), 1u);
  EXPECT_GT(s.posters[0].visible_pixels, 100);
}

// The pair is consistent: left pixel (u, v) and right pixel (u - d, v) show the same surface, so
// their colours agree up to sensor noise on textured surfaces (checked on the median).
TEST(SyntheticScene, RightViewMatchesLeftAtTrueDisparity) {
  SyntheticSceneOptions o = small(one_person_scene());
  o.noise_sigma = 0;
  const SyntheticScene s = render_scene(o, textures());
  std::vector<double> err;
  for (int v = 0; v < s.left.rows; v += 3) {
    for (int u = 0; u < s.left.cols; u += 3) {
      const float d = s.disparity.at<float>(v, u);
      if (!std::isfinite(d)) continue;
      const int ur = static_cast<int>(std::lround(u - d));
      if (ur < 0 || ur >= s.left.cols) continue;
      // Only where disparity is locally smooth (no occlusion boundary) and the match is integral.
      if (std::abs(d - std::round(d)) > 0.1f) continue;
      err.push_back(cv::norm(cv::Vec3d(s.left.at<cv::Vec3b>(v, u)) -
                             cv::Vec3d(s.right.at<cv::Vec3b>(v, ur))));
    }
  }
  ASSERT_GT(err.size(), 500u);
  std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
  constexpr double kMedianColourError = 6.0;
  EXPECT_LT(err[err.size() / 2], kMedianColourError);
}

TEST(SyntheticScene, FloorPlaneMatchesFloorPixels) {
  const SyntheticScene s = render_scene(small(one_person_scene()), textures());
  ASSERT_TRUE(s.rig.floor_plane.has_value());
  ASSERT_TRUE(s.rig.camera_height.has_value());
  EXPECT_DOUBLE_EQ(*s.rig.camera_height, 2.4);
  const cv::Vec4d pl = *s.rig.floor_plane;
  const double f = s.rig.focal_px();
  const cv::Point2d c = s.rig.principal_point();
  int checked = 0;
  constexpr double kPlaneTolM = 1e-3;
  for (int v = 0; v < s.left.rows; v += 4) {
    for (int u = 0; u < s.left.cols; u += 4) {
      if (label_kind(s.labels.at<std::uint16_t>(v, u)) != SyntheticLabel::kFloor) continue;
      const double z = s.depth.at<float>(v, u);
      const cv::Vec3d p((u - c.x) * z / f, (v - c.y) * z / f, z);
      EXPECT_NEAR(pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] + pl[3], 0.0, kPlaneTolM * z);
      ++checked;
    }
  }
  EXPECT_GT(checked, 500);
  // Disparity is f B / Z.
  const double fb = f * s.rig.baseline_m();
  EXPECT_NEAR(s.disparity.at<float>(200, 160),
              fb / static_cast<double>(s.depth.at<float>(200, 160)), 1e-3);
}

TEST(SyntheticScene, SameSeedSameImages) {
  const SyntheticScene a = render_scene(small(one_person_scene()), textures());
  const SyntheticScene b = render_scene(small(one_person_scene()), textures());
  EXPECT_EQ(cv::norm(a.left, b.left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.right, b.right, cv::NORM_INF), 0.0);
}

TEST(SyntheticScene, RandomScenesPlaceVisibleHeadsInRange) {
  RandomSceneOptions ro;
  int heads = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const SyntheticSceneOptions o = random_scene_options(ro, seed, textures());
    EXPECT_GE(o.people.size(), 1u);
    EXPECT_LE(o.people.size(), 3u);
    const SyntheticScene s = render_scene(o, textures());
    for (const SyntheticHead& h : s.heads) {
      EXPECT_TRUE(h.in_image) << h;
      EXPECT_GE(h.center_left[2], ro.min_head_depth_m - 0.01) << h;
      EXPECT_LE(h.center_left[2], ro.max_head_depth_m + 0.01) << h;
      ++heads;
    }
  }
  EXPECT_GE(heads, 4);
}

// Rows are split across threads; the images must not depend on how.
TEST(SyntheticScene, ThreadsDoNotChangeTheImages) {
  SyntheticSceneOptions o = small(one_person_scene());
  o.threads = 1;
  const SyntheticScene a = render_scene(o, textures());
  o.threads = 3;
  const SyntheticScene b = render_scene(o, textures());
  EXPECT_EQ(cv::norm(a.left, b.left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.disparity, b.disparity, cv::NORM_INF), 0.0);
  EXPECT_GT(a.render_ms, 0.0);
}

TEST(SyntheticScene, WritesExamplesWhenAsked) {
  // HEADLOC_SYNTHETIC_OUT=/tmp/x keeps a few example pairs to look at; by default they go to a
  // temporary folder and are read back.
  const char* out = std::getenv("HEADLOC_SYNTHETIC_OUT");
  const std::filesystem::path dir =
      out != nullptr ? std::filesystem::path(out)
                     : std::filesystem::temp_directory_path() / "headloc_synthetic_examples";
  std::filesystem::create_directories(dir);
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const SyntheticScene s = render_scene(random_scene_options({}, seed, textures()), textures());
    cv::Mat both, disp;
    cv::hconcat(s.left, s.right, both);
    for (const SyntheticHead& h : s.heads) cv::rectangle(both, h.box_left, {0, 255, 0}, 1);
    const std::string stem = (dir / ("scene" + std::to_string(seed))).string();
    save_image(stem + "_pair.png", both);
    save_image(stem + "_left.png", s.left);
    save_image(stem + "_right.png", s.right);
    cv::Mat d = s.disparity.clone();
    cv::patchNaNs(d, 0);
    cv::threshold(d, d, 200, 0, cv::THRESH_TOZERO_INV);
    d.convertTo(disp, CV_8U, 4.0);
    save_image(stem + "_disp.png", disp);
    EXPECT_EQ(load_image(stem + "_pair.png").cols, 2 * s.left.cols);
    EXPECT_EQ(load_image(stem + "_disp.png").size(), s.left.size());
  }
  if (out == nullptr) std::filesystem::remove_all(dir);
}

TEST(SyntheticScene, RejectsBadOptions) {
  SyntheticSceneOptions o = one_person_scene();
  o.people[0].height_m = 3.0;
  try {
    o.validate();
    FAIL() << "expected OptionError";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("people[0].height_m"), std::string::npos) << e.what();
  }
  o = one_person_scene();
  o.focal_px = -1;
  EXPECT_THROW(render_scene(o, textures()), OptionError);
  EXPECT_THROW(load_synthetic_textures("/nonexistent/faces"), FileError);
}

// The cached cell (SyntheticBackdrop) gives the same views as a full render: people in posed
// bodies and a box appended after the backdrop's.
TEST(SyntheticBackdrop, RendersTheSameAsAFullRender) {
  SyntheticSceneOptions o = small(one_person_scene());
  const SyntheticBackdrop backdrop = render_backdrop(o, textures());
  o.people[0].pose = SyntheticPose::kWalking;
  SyntheticPerson q;
  q.floor_xy_m = {-0.8, 2.2};
  q.pose = SyntheticPose::kCarrying;
  q.carried_box_lift_m = 0.4;
  o.people.push_back(q);
  SyntheticBox moving;
  moving.floor_xy_m = {1.0, 2.5};
  moving.size_m = {0.3, 0.3, 1.2};
  o.boxes.push_back(moving);
  o.seed = 77;
  const SyntheticScene full = render_scene(o, textures());
  const SyntheticScene cached = render_scene(o, textures(), backdrop);
  constexpr int kTies = 4;  // pixels where two surfaces meet at the same depth may differ
  cv::Mat diff;
  cv::absdiff(full.left, cached.left, diff);
  EXPECT_LE(cv::countNonZero(diff.reshape(1) > 0), kTies);
  cv::absdiff(full.right, cached.right, diff);
  EXPECT_LE(cv::countNonZero(diff.reshape(1) > 0), kTies);
  EXPECT_LE(cv::countNonZero(full.labels != cached.labels), kTies);
  ASSERT_EQ(cached.heads.size(), 2u);
  EXPECT_EQ(cached.heads[1].visible_pixels, full.heads[1].visible_pixels);
  // The moving box and the people are in the cached render (not just the backdrop).
  EXPECT_GT(cv::countNonZero(cached.labels == make_label(SyntheticLabel::kBox, 1)), 50);
  EXPECT_GT(cv::countNonZero(cached.labels == make_label(SyntheticLabel::kBody, 1)), 50);
}

TEST(SyntheticBackdrop, OptionsThatDoNotExtendTheBackdropAreRefused) {
  const SyntheticSceneOptions o = small(one_person_scene());
  const SyntheticBackdrop backdrop = render_backdrop(o, textures());
  SyntheticSceneOptions other = o;
  other.tilt_rad += 0.1;
  EXPECT_THROW(render_scene(other, textures(), backdrop), Error);
  other = o;
  other.boxes[0].floor_xy_m.x += 0.5;  // a backdrop box moved
  EXPECT_THROW(render_scene(other, textures(), backdrop), Error);
  other = o;
  other.boxes.clear();
  EXPECT_THROW(render_scene(other, textures(), backdrop), Error);
}

// The nearest body part, not the feet: shoulders and hands of a standing adult reach 0.15-0.3 m
// from the point between the feet; a person bending towards the point reaches much further.
TEST(PersonFloorDistance, IsTheNearestBodyPartNotTheFeet) {
  const SyntheticSceneOptions o;
  SyntheticPerson p;
  p.floor_xy_m = {0.0, 3.0};
  p.pose = SyntheticPose::kStanding;
  const cv::Point2d in_front(0.0, 1.5), beside(1.5, 3.0);  // the person faces the camera (-y)
  const double front = person_floor_distance(p, in_front, o, textures());
  const double side = person_floor_distance(p, beside, o, textures());
  EXPECT_GT(front, 1.5 - 0.3);
  EXPECT_LT(front, 1.5 - 0.08);
  EXPECT_GT(side, 1.5 - 0.35);  // the shoulders and arms, sideways
  EXPECT_LT(side, 1.5 - 0.15);
  p.pose = SyntheticPose::kBending;
  EXPECT_LT(person_floor_distance(p, in_front, o, textures()), 1.5 - 0.4);
  p.pose = SyntheticPose::kCarrying;
  p.carried_box_lift_m = 0.45;
  EXPECT_LT(person_floor_distance(p, in_front, o, textures()), front - 0.1);  // the box
  p.pose = SyntheticPose::kClassic;
  const double classic = person_floor_distance(p, beside, o, textures());
  EXPECT_NEAR(classic, 1.5 - 0.245 - 0.045, 0.01);  // the classic body's arm column
}

TEST(SyntheticScene, ACarriedBoxCanBeHeldInFrontOfTheFace) {
  SyntheticSceneOptions o = small(SyntheticSceneOptions{});
  SyntheticPerson p;
  p.floor_xy_m = {0.0, 2.5};
  p.pose = SyntheticPose::kCarrying;
  o.people = {p};
  const auto top_row = [&](double lift) {
    o.people[0].carried_box_lift_m = lift;
    const SyntheticScene s = render_scene(o, textures());
    return cv::boundingRect(s.labels == make_label(SyntheticLabel::kBox, 230)).y;
  };
  EXPECT_LT(top_row(0.45), top_row(0.0) - 10);
  o.people[0].carried_box_lift_m = 0.7;
  EXPECT_THROW(o.validate(), OptionError);
}

}  // namespace
}  // namespace headloc
