#include "headloc/head/head_locator.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/head/head_verifier.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/head_truth.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

const std::filesystem::path kFaces = std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces";

const SyntheticTextures& textures() {
  static const SyntheticTextures t = load_synthetic_textures(kFaces);
  return t;
}

// One standing person facing the camera at 2.5 m, a face poster beside them.
SyntheticSceneOptions person_and_poster() {
  SyntheticSceneOptions o;
  SyntheticPerson p;
  p.floor_xy_m = {0.3, 2.6};
  p.face_index = 4;
  o.people.push_back(p);
  SyntheticPoster poster;
  poster.floor_xy_m = {-0.8, 3.2};
  poster.bottom_m = 1.4;
  poster.width_m = 0.3;
  poster.height_m = 0.39;
  poster.image_index = 6;
  o.posters.push_back(poster);
  return o;
}

cv::Mat rule_skin(const cv::Mat& bgr) {
  cv::Mat mask;
  SkinClassifier::rule_based().classify(bgr, mask);
  return mask;
}

// The integral-image correlation equals the naive Pearson formula on random binary images.
TEST(HeadSilhouette, CorrelationMatchesReference) {
  HeadLocatorOptions o;
  const cv::Mat model = head_silhouette(24, 36, o);
  ASSERT_EQ(model.size(), cv::Size(24, 36));
  const int area = cv::countNonZero(model);
  EXPECT_GT(area, 24 * 36 / 3);
  EXPECT_LT(area, 24 * 36 * 3 / 4);
  // The model correlates perfectly with itself and -1 with its complement.
  constexpr double kTol = 1e-9;
  EXPECT_NEAR(reference_correlation(model, model), 1.0, kTol);
  EXPECT_NEAR(reference_correlation(1 - model, model), -1.0, kTol);
  // A uniform window has no variance: C = 0 by definition.
  EXPECT_EQ(reference_correlation(cv::Mat::ones(36, 24, CV_8UC1), model), 0.0);
  // Top row is empty (0.1 b margin) and the neck reaches the bottom row.
  EXPECT_EQ(cv::countNonZero(model.row(0)), 0);
  EXPECT_GT(cv::countNonZero(model.row(35)), 0);
  EXPECT_LT(cv::countNonZero(model.row(35)), 24 / 2 + 1);
}

// The fast path (integral image + model bands) agrees with the naive formula, for windows inside
// the image and for windows that leave it (only the in-image part counts).
TEST(HeadSilhouette, IntegralCorrelationMatchesReference) {
  HeadLocatorOptions o;
  std::mt19937 rng(11);
  cv::Mat slice(60, 80, CV_8UC1);
  for (int v = 0; v < slice.rows; ++v) {
    for (int u = 0; u < slice.cols; ++u) slice.at<std::uint8_t>(v, u) = (rng() % 3 == 0) ? 1 : 0;
  }
  // A head-like blob so that C is far from 0 somewhere.
  cv::ellipse(slice, {40, 25}, {9, 12}, 0, 0, 360, 1, cv::FILLED);
  constexpr double kTol = 1e-9;
  const cv::Rect image(0, 0, slice.cols, slice.rows);
  int checked = 0;
  for (const cv::Size size : {cv::Size(24, 36), cv::Size(13, 20)}) {
    const cv::Mat model = head_silhouette(size.width, size.height, o);
    for (int y = -8; y < slice.rows - 10; y += 5) {
      for (int x = -6; x < slice.cols - 6; x += 7) {
        const cv::Rect window(x, y, size.width, size.height);
        const cv::Rect inside = window & image;
        const cv::Mat m = model(cv::Rect(inside.x - x, inside.y - y, inside.width, inside.height));
        const double ref = reference_correlation(slice(inside), m);
        EXPECT_NEAR(integral_correlation(slice, x, y, size.width, size.height, o), ref, kTol)
            << "window " << window;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 50);
  EXPECT_GT(integral_correlation(slice, 31, 11, 18, 24, o), 0.3);
}

TEST(HeadLocator, FindsThePersonAndRejectsThePoster) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  HeadLocatorOptions o;
  o.keep_rejected = true;
  const HeadLocator locator(s.rig, o);
  const HeadLocatorResult r = locator.locate(s.left, s.disparity, rule_skin(s.left));
  ASSERT_EQ(s.heads.size(), 1u);
  std::vector<cv::Vec3d> centers;
  std::vector<cv::Rect> boxes;
  for (const HeadDetection& h : r.heads) {
    centers.push_back(h.center_left);
    boxes.push_back(h.box);
  }
  const HeadMatchResult m = match_heads(s, centers, boxes);
  EXPECT_EQ(m.found, 1) << s.heads[0];
  EXPECT_EQ(m.false_heads, 0);
  EXPECT_EQ(m.poster_hits, 0);
  for (const HeadDetection& h : r.heads) std::cout << "  " << h << "\n";
  ASSERT_FALSE(m.center_errors_m.empty());
  constexpr double kCentreTolM = 0.05;  // with exact disparity
  EXPECT_LT(m.center_errors_m[0], kCentreTolM);
  EXPECT_TRUE(r.floor_known);
  EXPECT_GT(r.windows_total, r.windows_in_geometry);
  EXPECT_GT(r.windows_in_geometry, r.windows_scored);
  EXPECT_GT(r.timing.total_ms, 0.0);
}

// A face-sized board floating at head height beside the person: nothing where its shoulders
// would be (the room is behind it), so the body test rejects it; the person's shoulder strip is
// full. Without the body test the relief test still rejects the board (exact disparity: flat).
TEST(HeadLocator, AFaceOnABoardInTheAirHasNoBody) {
  SyntheticSceneOptions so = person_and_poster();
  so.posters[0].width_m = 0.22;
  so.posters[0].height_m = 0.29;
  so.posters[0].bottom_m = 1.5;
  so.posters[0].floor_xy_m = {-0.7, 3.0};
  const SyntheticScene s = render_scene(so, textures());
  HeadLocatorOptions o;
  o.decision = HeadDecision::kHandCuts;  // the hand-set cuts (reference path) under test
  o.keep_rejected = true;
  const auto poster_candidates = [&](const HeadLocatorResult& r) {
    std::vector<HeadDetection> out;
    std::vector<HeadDetection> all = r.rejected;
    all.insert(all.end(), r.heads.begin(), r.heads.end());
    for (const HeadDetection& h : all) {
      const cv::Point c(h.box.x + h.box.width / 2, h.box.y + h.box.height / 2);
      if (label_kind(s.labels.at<std::uint16_t>(c)) == SyntheticLabel::kPoster) out.push_back(h);
    }
    return out;
  };
  const HeadLocatorResult r = HeadLocator(s.rig, o).locate(s.left, s.disparity, rule_skin(s.left));
  ASSERT_EQ(r.heads.size(), 1u);
  EXPECT_LT(cv::norm(r.heads[0].center_left - s.heads[0].center_left), 0.05);
  constexpr double kPersonMinFill = 0.6;  // torso under the head: most of the strip
  EXPECT_GT(r.heads[0].below_fill, kPersonMinFill);
  const std::vector<HeadDetection> posters = poster_candidates(r);
  ASSERT_FALSE(posters.empty()) << "the board should at least be a candidate";
  for (const HeadDetection& p : posters) {
    EXPECT_STREQ(p.rejected_by, "no body") << p;
    EXPECT_LT(p.below_fill, o.min_below_fill) << p;
  }
  EXPECT_GE(r.rejections.no_body, 1);

  o.min_below_fill = 0;
  const HeadLocatorResult off =
      HeadLocator(s.rig, o).locate(s.left, s.disparity, rule_skin(s.left));
  ASSERT_EQ(off.heads.size(), 1u);
  EXPECT_EQ(off.rejections.no_body, 0);
  for (const HeadDetection& p : poster_candidates(off)) EXPECT_STRNE(p.rejected_by, "") << p;
}

// A box whose top is at sitting-head height, 4.3 m away, seen from 2.4 m above: its top corner is
// convex and head-sized in depth, and its level top goes on beside it. Composed after tuning
// scene 1142 (where such a corner passed every other test), in six placements (two positions,
// three yaws): with the level-surface test no head is reported on a box in any of them while both
// people are found; without it at least one corner is taken for a head.
SyntheticSceneOptions box_beside_people(double box_x, double yaw) {
  SyntheticSceneOptions o;
  SyntheticPerson near, far;
  near.floor_xy_m = {-0.54, 1.2};
  near.height_m = 1.59;
  near.face_index = 2;
  far.floor_xy_m = {1.8, 4.43};
  far.height_m = 1.76;
  far.face_index = 16;
  o.people = {near, far};
  SyntheticBox box;
  box.floor_xy_m = {box_x, 4.3};
  box.size_m = {0.44, 0.72, 1.18};
  box.yaw_rad = yaw;
  box.texture_index = 88;
  o.boxes = {box};
  return o;
}

TEST(HeadLocator, ABoxCornerBesideItsLevelTopIsNotAHead) {
  HeadLocatorOptions o;
  o.decision = HeadDecision::kHandCuts;  // the hand-set cuts (reference path) under test
  o.keep_rejected = true;
  HeadLocatorOptions off = o;
  off.max_level_share = 1;
  int corners_without_test = 0, level_rejections = 0;
  for (const double box_x : {-1.06, -0.8}) {
    for (const double yaw : {-0.46, -0.2, 0.3}) {
      const SyntheticScene s = render_scene(box_beside_people(box_x, yaw), textures());
      const auto on_box = [&](const HeadDetection& h) {
        const cv::Point c(h.box.x + h.box.width / 2, h.box.y + h.box.height / 2);
        return label_kind(s.labels.at<std::uint16_t>(c)) == SyntheticLabel::kBox;
      };
      const cv::Mat skin = rule_skin(s.left);
      const HeadLocatorResult r = HeadLocator(s.rig, o).locate(s.left, s.disparity, skin);
      std::vector<cv::Vec3d> centers;
      std::vector<cv::Rect> boxes;
      for (const HeadDetection& h : r.heads) {
        EXPECT_FALSE(on_box(h)) << "box at x " << box_x << ", yaw " << yaw << ": " << h;
        EXPECT_LE(h.level_share, o.max_level_share) << h;
        centers.push_back(h.center_left);
        boxes.push_back(h.box);
      }
      EXPECT_EQ(match_heads(s, centers, boxes).found, 2) << "box at x " << box_x << ", yaw " << yaw;
      for (const HeadDetection& h : r.rejected) {
        if (std::string(h.rejected_by) == "beside a level surface") {
          EXPECT_GT(h.level_share, o.max_level_share);
          level_rejections += on_box(h) ? 1 : 0;
        }
      }
      const HeadLocatorResult without = HeadLocator(s.rig, off).locate(s.left, s.disparity, skin);
      corners_without_test +=
          static_cast<int>(std::count_if(without.heads.begin(), without.heads.end(), on_box));
    }
  }
  EXPECT_GE(level_rejections, 1);
  EXPECT_GE(corners_without_test, 1);
}

TEST(HeadLocator, FewFalseHeadsPresetIsStricterAndStillFindsThePerson) {
  const HeadLocatorOptions strict = HeadLocatorOptions::few_false_heads();
  EXPECT_NO_THROW(strict.validate());
  const HeadLocatorOptions defaults;
  EXPECT_GE(strict.score_threshold, defaults.score_threshold);
  EXPECT_GE(strict.min_relief_t, defaults.min_relief_t);
  EXPECT_LE(strict.max_side_fill, defaults.max_side_fill);
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocatorResult r =
      HeadLocator(s.rig, strict).locate(s.left, s.disparity, rule_skin(s.left));
  ASSERT_EQ(r.heads.size(), 1u);
  constexpr double kCentreTolM = 0.05;
  EXPECT_LT(cv::norm(r.heads[0].center_left - s.heads[0].center_left), kCentreTolM);
}

TEST(HeadLocator, GeometryTablePrunesWindows) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocator with(s.rig);
  EXPECT_LT(with.geometry_admitted_share(), 0.8);
  EXPECT_GT(with.geometry_admitted_share(), 0.05);
  HeadLocatorOptions off;
  off.use_geometry = false;
  const HeadLocator without(s.rig, off);
  EXPECT_EQ(without.geometry_admitted_share(), 1.0);
}

// The fit itself is tested in floor_fit_test.
TEST(HeadLocator, EstimatesTheFloorWhenTheRigHasNone) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  Rig rig = s.rig;
  rig.floor_plane.reset();
  rig.camera_height.reset();
  const HeadLocator locator(rig);
  const HeadLocatorResult r = locator.locate(s.left, s.disparity, rule_skin(s.left));
  EXPECT_TRUE(r.floor_known) << r.floor_refused;
  EXPECT_EQ(r.floor_refused, "");
  ASSERT_TRUE(r.floor_plane);
  EXPECT_NEAR((*r.floor_plane)[3], (*s.rig.floor_plane)[3], 0.03);
  EXPECT_EQ(r.heads.size(), 1u);
}

// No valid disparity: no heads. No skin: the person is still found by the depth-only pass, with
// a lower score (t C); with that pass off, no skin gives no heads.
TEST(HeadLocator, NoSkinOrNoDisparity) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocator locator(s.rig);
  const cv::Mat skin = rule_skin(s.left);
  const HeadLocatorResult with_skin = locator.locate(s.left, s.disparity, skin);
  ASSERT_EQ(with_skin.heads.size(), 1u);
  const cv::Mat holes(s.left.size(), CV_32FC1, cv::Scalar(std::numeric_limits<double>::infinity()));
  EXPECT_TRUE(locator.locate(s.left, holes, skin).heads.empty());
  const cv::Mat no_skin = cv::Mat::zeros(s.left.size(), CV_8UC1);
  const HeadLocatorResult r = locator.locate(s.left, s.disparity, no_skin);
  ASSERT_EQ(r.heads.size(), 1u);
  EXPECT_TRUE(r.heads[0].depth_only);
  EXPECT_EQ(r.heads[0].skin_share, 0.0);
  EXPECT_LT(r.heads[0].score, with_skin.heads[0].score);
  // Both kept by the shipped verifier (the default). The reported score is s (lower without
  // skin); the verifier's p is not necessarily lower (a head-like depth shape is a head).
  EXPECT_GE(with_skin.heads[0].probability, shipped_head_verifier()->threshold);
  EXPECT_GE(r.heads[0].probability, shipped_head_verifier()->threshold);
  EXPECT_LT(cv::norm(r.heads[0].center_left - s.heads[0].center_left), 0.1);
  HeadLocatorOptions skin_only;
  skin_only.depth_only_search = false;
  EXPECT_TRUE(HeadLocator(s.rig, skin_only).locate(s.left, s.disparity, no_skin).heads.empty());
}

// Disparities with holes at random (unmatched pixels, not interpolated). With 30% of them invalid
// the person is found within 10 cm and nothing else is. With 70% nothing may be found but the
// person (today he is lost: the slice images are too sparse for the correlation, so what
// protects him then is the monitor's disparity coverage fault, not the locator).
cv::Mat with_holes(const cv::Mat& disparity, int tenths, unsigned seed) {
  cv::Mat sparse = disparity.clone();
  std::mt19937 rng(seed);
  for (int v = 0; v < sparse.rows; ++v) {
    for (int u = 0; u < sparse.cols; ++u) {
      if (static_cast<int>(rng() % 10) < tenths) {
        sparse.at<float>(v, u) = std::numeric_limits<float>::quiet_NaN();
      }
    }
  }
  return sparse;
}

TEST(HeadLocator, HolesInTheDisparityNeverMakeFalseHeads) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocator locator(s.rig);
  const cv::Mat skin = rule_skin(s.left);
  const HeadLocatorResult r30 = locator.locate(s.left, with_holes(s.disparity, 3, 7), skin);
  ASSERT_EQ(r30.heads.size(), 1u);
  EXPECT_LT(cv::norm(r30.heads[0].center_left - s.heads[0].center_left), 0.1) << r30.heads[0];
  const HeadLocatorResult r70 = locator.locate(s.left, with_holes(s.disparity, 7, 7), skin);
  for (const HeadDetection& h : r70.heads) {
    EXPECT_LT(cv::norm(h.center_left - s.heads[0].center_left), 0.1) << "false head " << h;
  }
}

// Verification reads only measured pixels. Half the columns (the odd ones) of the head region are
// unmeasured and the dense map carries the background's disparity there (what hole filling beside a
// depth edge does): without the validity mask the head looks half as wide and is rejected; with it,
// the measurements use the measured rows and the head is found.
TEST(HeadLocator, VerifiesOnMeasuredPixelsOnly) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocator locator(s.rig);
  const cv::Mat skin = rule_skin(s.left);
  const cv::Rect head = s.heads[0].box_left;
  const cv::Rect region(head.x - head.width / 2, head.y, head.width * 2, head.height);
  cv::Mat filled = s.disparity.clone();
  cv::Mat valid(s.disparity.size(), CV_8UC1, cv::Scalar(255));
  const float background = 8.0f;  // about 7 m
  // Odd columns: the search grid (every second pixel) reads the even ones, so the candidates are
  // the same in both runs and only the verification differs.
  for (int u = region.x | 1; u < region.br().x; u += 2) {
    filled(cv::Rect(u, region.y, 1, region.height)).setTo(static_cast<double>(background));
    valid(cv::Rect(u, region.y, 1, region.height)).setTo(0);
  }
  HeadLocatorOptions keep;
  keep.keep_rejected = true;
  const HeadLocatorResult measured =
      HeadLocator(s.rig, keep).locate(s.left, filled, skin, cv::Mat(), valid);
  ASSERT_EQ(measured.heads.size(), 1u);
  const HeadDetection& found = measured.heads[0];
  EXPECT_LT(cv::norm(found.center_left - s.heads[0].center_left), 0.1);
  // The same head measured on the dense map: the filled columns halve its width; on measured
  // pixels only it is the full head's. The shape grid's head cell (row 1, centre column) reads
  // the mask too: about half its samples are unmeasured, none on the dense map.
  const HeadLocatorResult dense = HeadLocator(s.rig, keep).locate(s.left, filled, skin);
  const HeadDetection* same = nullptr;
  for (const auto* list : {&dense.heads, &dense.rejected}) {
    for (const HeadDetection& d : *list) {
      if (cv::norm(d.center_left - s.heads[0].center_left) < 0.1) same = &d;
    }
  }
  ASSERT_NE(same, nullptr);
  EXPECT_LT(same->width_ratio, 0.75 * found.width_ratio);
  const size_t head_cell = size_t{kShapeCols} + size_t{kShapeCols} / 2;
  EXPECT_EQ(same->shape_measured[head_cell], 1.0f);
  EXPECT_GT(found.shape_measured[head_cell], 0.3f);
  EXPECT_LT(found.shape_measured[head_cell], 0.7f);
  // The hand-set cuts reject the half-width head (size) and find the head on measured pixels.
  HeadLocatorOptions cuts = keep;
  cuts.decision = HeadDecision::kHandCuts;
  EXPECT_TRUE(HeadLocator(s.rig, cuts).locate(s.left, filled, skin).heads.empty());
  EXPECT_EQ(HeadLocator(s.rig, cuts).locate(s.left, filled, skin, cv::Mat(), valid).heads.size(),
            1u);
  // A mask of another size is an error naming it.
  EXPECT_THROW(locator.locate(s.left, filled, skin, cv::Mat(), cv::Mat::zeros(10, 10, CV_8UC1)),
               Error);
}

// Issue 11: a person standing 0.4 m in front of a textured wall, a machine (a box 1.0 m high)
// beside him, face visible, no floor in view; the rig has no floor (as `headloc-calibrate` makes
// it). Before (69aa88a) the RANSAC fit took a plane through the wall, the machine and the person
// for the floor ([0.099, -0.414, -0.905, 1.470]: 65 degrees from the camera's vertical, while the
// camera is pitched 9 degrees), the geometry table then pruned every window and locate returned 0
// heads with 0 candidates. Now the fit refuses that plane (points under it), the height gate is
// off, and the head is found, by the default decision: the shipped verifier (which missed him,
// p 0.51, until it was trained on frames without a floor too; docs/head.md "Floors").
SyntheticSceneOptions person_before_a_wall() {
  SyntheticSceneOptions o;
  o.camera_height_m = 1.6;
  o.tilt_rad = 0.15;
  o.room_depth_m = 2.0;
  SyntheticPerson p;
  p.floor_xy_m = {0.0, 1.6};
  p.face_index = 4;
  o.people.push_back(p);
  SyntheticBox machine;
  machine.floor_xy_m = {-0.6, 1.5};
  machine.size_m = {0.6, 0.6, 1.0};
  o.boxes.push_back(machine);
  return o;
}

TEST(HeadLocator, PersonBeforeAWallWithNoFloorInView) {
  const SyntheticScene s = render_scene(person_before_a_wall(), textures());
  int floor_pixels = 0;
  for (int v = 0; v < s.labels.rows; ++v) {
    for (int u = 0; u < s.labels.cols; ++u) {
      floor_pixels += label_kind(s.labels.at<std::uint16_t>(v, u)) == SyntheticLabel::kFloor;
    }
  }
  ASSERT_EQ(floor_pixels, 0);
  Rig rig = s.rig;
  rig.floor_plane.reset();
  rig.camera_height.reset();
  DisparityOptions d;
  d.max_disparity = 96;  // the head is 1.5 m away: f B / z = 38 px, the wall 29 px
  d.block = 9;
  DisparityEngine engine(d);
  const DisparityResult& disp = engine.compute(s.left, s.right);
  HeadLocatorOptions o;  // the default decision: the shipped verifier
  ASSERT_EQ(o.decision, HeadDecision::kVerifier);
  o.unreliable_left_px = d.max_disparity;
  o.keep_rejected = true;  // for the message below
  const HeadLocatorResult r =
      HeadLocator(rig, o).locate(s.left, disp.disparity, rule_skin(s.left), s.right, disp.valid);
  EXPECT_FALSE(r.floor_known) << *r.floor_plane;
  std::string rejected;
  for (const HeadDetection& h : r.rejected) {
    rejected += " (" + std::to_string(h.center_left[0]) + ", " + std::to_string(h.center_left[1]) +
                ", " + std::to_string(h.center_left[2]) + ") p " + std::to_string(h.probability);
  }
  EXPECT_FALSE(r.floor_refused.empty());
  std::vector<cv::Vec3d> centers;
  std::vector<cv::Rect> boxes;
  for (const HeadDetection& h : r.heads) {
    centers.push_back(h.center_left);
    boxes.push_back(h.box);
  }
  const HeadMatchResult m = match_heads(s, centers, boxes);
  EXPECT_EQ(m.found, 1) << "floor refused: " << r.floor_refused << "; true centre "
                        << s.heads[0].center_left << "; rejected:" << rejected;
  EXPECT_EQ(m.false_heads, 0);
}

// A crouching person (head top 1.0 m above the floor, centre about 0.88 m) is found with the
// default height range (0.5..2.1 m); with the former lower bound (1.0 m, a sitting adult) the
// height test rejected him.
TEST(HeadLocator, FindsACrouchingPerson) {
  SyntheticSceneOptions so;
  SyntheticPerson p;
  p.floor_xy_m = {0.2, 2.4};
  p.height_m = 1.0;
  p.face_index = 4;
  so.people.push_back(p);
  const SyntheticScene s = render_scene(so, textures());
  ASSERT_EQ(s.heads.size(), 1u);
  HeadLocatorOptions o;
  o.decision = HeadDecision::kHandCuts;  // the height range is a hand-set cut
  const HeadLocatorResult r = HeadLocator(s.rig, o).locate(s.left, s.disparity, rule_skin(s.left));
  ASSERT_EQ(r.heads.size(), 1u);
  EXPECT_LT(cv::norm(r.heads[0].center_left - s.heads[0].center_left), 0.1);
  EXPECT_LT(r.heads[0].height_m, 1.0);
  EXPECT_GT(r.heads[0].height_m, o.min_head_height_m);
  o.min_head_height_m = 1.0;
  EXPECT_TRUE(HeadLocator(s.rig, o).locate(s.left, s.disparity, rule_skin(s.left)).heads.empty());
}

// The back of a head (the person faces away) seen by a greyscale camera (no skin anywhere) on the
// SAD disparity: found by its depth shape alone, with a lower score; the skin-filtered search
// alone finds nothing.
TEST(HeadLocator, FindsTheBackOfAHeadByItsDepthShape) {
  SyntheticSceneOptions so;
  SyntheticPerson p;
  p.floor_xy_m = {0.2, 2.6};
  p.yaw_rad = M_PI;
  so.people.push_back(p);
  const SyntheticScene s = render_scene(so, textures());
  const cv::Mat skin = cv::Mat::zeros(s.left.size(), CV_8UC1);
  DisparityOptions d;
  d.max_disparity = 64;
  d.block = 9;
  DisparityEngine engine(d);
  const DisparityResult& disp = engine.compute(s.left, s.right);
  HeadLocatorOptions o;
  o.unreliable_left_px = d.max_disparity;
  const HeadLocatorResult r =
      HeadLocator(s.rig, o).locate(s.left, disp.disparity, skin, s.right, disp.valid);
  std::vector<cv::Vec3d> centers;
  std::vector<cv::Rect> boxes;
  for (const HeadDetection& h : r.heads) {
    centers.push_back(h.center_left);
    boxes.push_back(h.box);
  }
  const HeadMatchResult m = match_heads(s, centers, boxes);
  ASSERT_EQ(m.found, 1);
  EXPECT_EQ(m.false_heads, 0);
  EXPECT_TRUE(r.heads[0].depth_only);
  EXPECT_LT(r.heads[0].score, o.t + 1e-9);         // s = t C with P = 0
  ASSERT_EQ(o.decision, HeadDecision::kVerifier);  // the shipped verifier kept it
  EXPECT_GE(r.heads[0].probability, shipped_head_verifier()->threshold);
  o.depth_only_search = false;
  const HeadLocatorResult skin_only =
      HeadLocator(s.rig, o).locate(s.left, disp.disparity, skin, s.right, disp.valid);
  EXPECT_TRUE(skin_only.heads.empty());
}

TEST(HeadLocator, RejectsInputsOfTheWrongSize) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const HeadLocator locator(s.rig);
  cv::Mat small_disp;
  cv::resize(s.disparity, small_disp, {320, 240}, 0, 0, cv::INTER_NEAREST);
  try {
    locator.locate(s.left, small_disp, rule_skin(s.left));
    FAIL() << "expected Error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("disparity"), std::string::npos) << msg;
    EXPECT_NE(msg.find("640x480"), std::string::npos) << msg;
  }
  cv::Mat disp16;
  s.disparity.convertTo(disp16, CV_16S);
  EXPECT_THROW(locator.locate(s.left, disp16, rule_skin(s.left)), Error);
  EXPECT_THROW(locator.locate(s.left, s.disparity, cv::Mat::zeros(s.left.size(), CV_32FC1)), Error);
}

TEST(HeadLocatorOptions, ValidateNamesTheField) {
  HeadLocatorOptions o;
  o.slice_thickness_m = 0;
  try {
    o.validate();
    FAIL() << "expected OptionError";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("slice_thickness_m"), std::string::npos) << e.what();
  }
  o = HeadLocatorOptions{};
  o.t = 1.5;
  EXPECT_THROW(o.validate(), OptionError);
  o = HeadLocatorOptions{};
  o.min_below_fill = 1.2;
  EXPECT_THROW(o.validate(), OptionError);
  o = HeadLocatorOptions{};
  o.body_depth_tolerance_m = 0;
  EXPECT_THROW(o.validate(), OptionError);
  o = HeadLocatorOptions{};
  o.max_level_share = -0.1;
  EXPECT_THROW(o.validate(), OptionError);
  o = HeadLocatorOptions{};
  o.photometric_veto_se = -1;
  EXPECT_THROW(o.validate(), OptionError);
  o = HeadLocatorOptions{};
  o.matching_radius_px = -1;
  EXPECT_THROW(o.validate(), OptionError);
  // head_options_for: the engine's block radius and search range.
  DisparityOptions dopt;
  dopt.block = 9;
  dopt.max_disparity = 96;
  const HeadLocatorOptions fo = head_options_for(HeadLocatorOptions{}, dopt);
  EXPECT_EQ(fo.matching_radius_px, 4);
  EXPECT_EQ(fo.unreliable_left_px, 96);
  o = HeadLocatorOptions{};
  o.haar_cascade = "/nonexistent/cascade.xml";
  const Rig rig = make_rectified_rig({640, 480}, 480, {319.5, 239.5}, 0.12);
  EXPECT_THROW(HeadLocator(rig, o), FileError);
}

// Skipping the measurements and the photometric fit of candidates that none could make a head
// keeps every head (all its measurements) and every rejection count of the locator that takes them
// all.
// A model with thresholds per depth band decides each candidate by its centre's depth: a band at
// 1 takes nothing, a band at the model's single threshold takes what the single threshold takes
// there (with and without skipping futile measurements); verifier_threshold overrides the bands.
TEST(HeadLocator, BandedThresholdsDecideByTheCandidatesDepth) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  const cv::Mat skin = rule_skin(s.left);
  const HeadLocatorOptions flat;
  const HeadLocatorResult r0 = HeadLocator(s.rig, flat).locate(s.left, s.disparity, skin);
  ASSERT_EQ(r0.heads.size(), 1u);
  const double z = r0.heads[0].center_left[2];
  ASSERT_GT(z, 2.0);
  ASSERT_LT(z, 3.2);
  const double single = flat.verifier->threshold;
  const auto banded = [&](std::vector<double> t) {
    HeadVerifier m = *flat.verifier;
    m.band_upper_depth_m = {2.0, 3.2};
    m.band_thresholds = std::move(t);
    HeadLocatorOptions o;
    o.verifier = std::make_shared<const HeadVerifier>(m);
    return o;
  };
  // The person's band closed: no head there (nor anywhere else in this scene).
  const HeadLocatorOptions closed = banded({single, 1.0, single});
  EXPECT_TRUE(HeadLocator(s.rig, closed).locate(s.left, s.disparity, skin).heads.empty());
  // Only the person's band open, at the single threshold: the same head.
  HeadLocatorOptions open = banded({1.0, single, 1.0});
  for (const bool skip : {true, false}) {
    open.skip_futile_measurements = skip;
    const HeadLocatorResult r = HeadLocator(s.rig, open).locate(s.left, s.disparity, skin);
    ASSERT_EQ(r.heads.size(), 1u) << "skip " << skip;
    EXPECT_EQ(r.heads[0].center_left, r0.heads[0].center_left);
    EXPECT_EQ(r.heads[0].probability, r0.heads[0].probability);
  }
  // A threshold of the options overrides the bands.
  HeadLocatorOptions overridden = closed;
  overridden.verifier_threshold = single;
  const HeadLocatorResult ro = HeadLocator(s.rig, overridden).locate(s.left, s.disparity, skin);
  ASSERT_EQ(ro.heads.size(), 1u);
  EXPECT_EQ(ro.heads[0].center_left, r0.heads[0].center_left);
}

TEST(HeadLocator, SkippingFutilePhotometricFitsKeepsTheHeads) {
  DisparityOptions d;
  d.max_disparity = 64;
  d.block = 9;
  std::vector<SyntheticSceneOptions> scenes = {person_and_poster(), person_before_a_wall()};
  SyntheticSceneOptions crouch;
  SyntheticPerson p;
  p.floor_xy_m = {-0.2, 2.2};
  p.height_m = 1.0;
  crouch.people = {p};
  crouch.seed = 3;
  scenes.push_back(crouch);
  int skipped = 0, rest_skipped = 0;
  for (const SyntheticSceneOptions& so : scenes) {
    const SyntheticScene s = render_scene(so, textures());
    const cv::Mat disparity = DisparityEngine(d).compute(s.left, s.right).disparity;
    const cv::Mat skin = rule_skin(s.left);
    HeadLocatorOptions o;
    o.unreliable_left_px = d.max_disparity;
    o.score_threshold = 0.3;  // more candidates to verify
    HeadLocatorOptions reference = o;
    reference.skip_futile_measurements = false;
    const HeadLocatorResult a = HeadLocator(s.rig, o).locate(s.left, disparity, skin, s.right);
    const HeadLocatorResult b =
        HeadLocator(s.rig, reference).locate(s.left, disparity, skin, s.right);
    EXPECT_EQ(b.photometric_skipped + b.rest_skipped, 0);
    skipped += a.photometric_skipped;
    rest_skipped += a.rest_skipped;
    ASSERT_EQ(a.heads.size(), b.heads.size());
    for (size_t i = 0; i < a.heads.size(); ++i) {
      EXPECT_EQ(a.heads[i].center_left, b.heads[i].center_left);
      EXPECT_EQ(a.heads[i].box, b.heads[i].box);
      EXPECT_EQ(a.heads[i].probability, b.heads[i].probability);
      EXPECT_EQ(a.heads[i].relief_m, b.heads[i].relief_m);
      EXPECT_EQ(a.heads[i].relief_t, b.heads[i].relief_t);
      EXPECT_EQ(a.heads[i].level_share, b.heads[i].level_share);
      EXPECT_EQ(a.heads[i].shape_dz, b.heads[i].shape_dz);
    }
    EXPECT_EQ(a.rejections.verifier, b.rejections.verifier);
    EXPECT_EQ(a.rejections.no_depth, b.rejections.no_depth);
    EXPECT_EQ(a.rejections.inside, b.rejections.inside);
    EXPECT_EQ(a.candidates.size(), b.candidates.size());
  }
  EXPECT_GT(skipped, 0);       // the rule did skip fits
  EXPECT_GT(rest_skipped, 0);  // and measurements
}

// The slices searched and the candidates measured side by side (HeadLocatorOptions::threads)
// give the one-thread result: the same candidates in the same order, the same counts, heads and
// rejected candidates, for the verifier, the hand-set cuts and no verification.
TEST(HeadLocator, SearchedAndVerifiedSideBySideGiveTheSameResult) {
  DisparityOptions d;
  d.max_disparity = 64;
  for (const SyntheticSceneOptions& so : {person_and_poster(), person_before_a_wall()}) {
    const SyntheticScene s = render_scene(so, textures());
    const cv::Mat disparity = DisparityEngine(d).compute(s.left, s.right).disparity;
    const cv::Mat skin = rule_skin(s.left);
    for (const int decision : {0, 1, 2}) {  // verifier, hand-set cuts, no verification
      for (const bool keep : {true, false}) {
        HeadLocatorOptions o;
        o.decision = decision == 1 ? HeadDecision::kHandCuts : HeadDecision::kVerifier;
        o.verify = decision != 2;
        o.unreliable_left_px = d.max_disparity;
        o.score_threshold = o.depth_only_score_threshold = 0.3;  // many candidates
        o.keep_rejected = keep;
        const HeadLocatorResult a = HeadLocator(s.rig, o).locate(s.left, disparity, skin, s.right);
        for (const int threads : {2, 3}) {
          o.threads = threads;
          const HeadLocatorResult b =
              HeadLocator(s.rig, o).locate(s.left, disparity, skin, s.right);
          EXPECT_EQ(a.windows_total, b.windows_total);
          EXPECT_EQ(a.windows_in_geometry, b.windows_in_geometry);
          EXPECT_EQ(a.windows_scored, b.windows_scored);
          EXPECT_EQ(a.slices_searched, b.slices_searched);
          ASSERT_EQ(a.candidates.size(), b.candidates.size()) << threads;
          ASSERT_GT(a.candidates.size(), 5u);
          for (size_t i = 0; i < a.candidates.size(); ++i) {
            EXPECT_EQ(a.candidates[i].box, b.candidates[i].box) << i;
            EXPECT_EQ(a.candidates[i].score, b.candidates[i].score) << i;
          }
          ASSERT_EQ(a.heads.size(), b.heads.size());
          for (size_t i = 0; i < a.heads.size(); ++i) {
            EXPECT_EQ(a.heads[i].center_left, b.heads[i].center_left);
            EXPECT_EQ(a.heads[i].probability, b.heads[i].probability);
            EXPECT_EQ(a.heads[i].relief_m, b.heads[i].relief_m);
          }
          ASSERT_EQ(a.rejected.size(), b.rejected.size());
          for (size_t i = 0; i < a.rejected.size(); ++i) {
            EXPECT_EQ(a.rejected[i].center_left, b.rejected[i].center_left) << i;
            EXPECT_STREQ(a.rejected[i].rejected_by, b.rejected[i].rejected_by) << i;
          }
          EXPECT_EQ(a.rejections.verifier, b.rejections.verifier);
          EXPECT_EQ(a.rejections.inside, b.rejections.inside);
          EXPECT_EQ(a.rejections.no_depth, b.rejections.no_depth);
          EXPECT_EQ(a.rejections.flat, b.rejections.flat);
          EXPECT_EQ(a.rejections.on_surface, b.rejections.on_surface);
          EXPECT_EQ(a.rest_skipped, b.rest_skipped);
          EXPECT_EQ(a.photometric_skipped, b.photometric_skipped);
        }
      }
    }
  }
  HeadLocatorOptions bad;
  bad.threads = 0;
  EXPECT_THROW(bad.validate(), OptionError);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

HeadDetection head_at(const cv::Vec3d& c, double score) {
  HeadDetection h;
  h.center_left = c;
  h.score = score;
  return h;
}

// A camera-frame floor 1.9 m below the camera, y pointing down: n = (0, -1, 0), d = 1.9.
const cv::Vec4d kFloor(0, -1, 0, 1.9);

TEST(OneHeadPerPerson, DropsTheShoulderUnderAHeadAndKeepsNeighbours) {
  HeadLocatorOptions o;  // radius 0.40 m, gap 0.12 m
  std::vector<HeadDetection> heads = {
      head_at({0.20, 0.30, 3.0}, 0.7),   // a shoulder: 0.3 m below the head, 0.2 m to its side
      head_at({0.00, 0.00, 3.0}, 0.6),   // the head
      head_at({0.55, 0.02, 3.0}, 0.5),   // a neighbour 0.55 m away at the same height
      head_at({-0.30, 0.35, 2.7}, 0.4),  // a sitting person 0.42 m away on the floor: kept
  };
  const std::vector<HeadDetection> dropped = drop_lower_heads_of_same_person(heads, kFloor, o);
  ASSERT_EQ(dropped.size(), 1u);
  EXPECT_DOUBLE_EQ(dropped[0].score, 0.7);
  EXPECT_STREQ(dropped[0].rejected_by, "below a head");
  ASSERT_EQ(heads.size(), 3u);
  EXPECT_DOUBLE_EQ(heads[0].score, 0.6);  // order kept
  EXPECT_DOUBLE_EQ(heads[1].score, 0.5);
  EXPECT_DOUBLE_EQ(heads[2].score, 0.4);
}

TEST(OneHeadPerPerson, SameHeightIsNotAShoulderAndRadiusZeroIsOff) {
  HeadLocatorOptions o;
  std::vector<HeadDetection> heads = {head_at({0.0, 0.0, 3.0}, 0.7),
                                      head_at({0.2, 0.05, 3.1}, 0.6)};  // 5 cm lower: two heads
  EXPECT_TRUE(drop_lower_heads_of_same_person(heads, kFloor, o).empty());
  EXPECT_EQ(heads.size(), 2u);
  std::vector<HeadDetection> stacked = {head_at({0.0, 0.0, 3.0}, 0.7),
                                        head_at({0.0, 0.3, 3.0}, 0.6)};
  o.same_person_radius_m = 0;
  EXPECT_TRUE(drop_lower_heads_of_same_person(stacked, kFloor, o).empty());
}

HeadDetection relief(double photo_m, double photo_se_m, double block_m, double block_t) {
  HeadDetection h;
  h.relief_photometric = true;
  h.relief_m = photo_m;
  h.relief_se_m = photo_se_m;
  h.relief_t = photo_m / photo_se_m;
  h.relief_block_m = block_m;
  h.relief_block_t = block_t;
  return h;
}

TEST(ReliefTest, FarHeadPassesOnBlockMatchingUnlessThePhotometricFitRulesItOut) {
  const HeadLocatorOptions o;  // 0.012 m at 3 se; agreed: block 0.015 m at 5 se, veto at 2 se
  EXPECT_TRUE(relief_is_convex(relief(0.08, 0.01, 0.0, 0.0), o));  // photometric, significant
  // 4 m away: the photometric fit says little (0.01 +- 0.03 m), block matching 0.08 m at 12 se.
  EXPECT_TRUE(relief_is_convex(relief(0.01, 0.03, 0.08, 12), o));
  // A flat board: the photometric fit is precise (0.002 +- 0.003 m) and vetoes a convex-looking
  // block-matching relief.
  EXPECT_FALSE(relief_is_convex(relief(0.002, 0.003, 0.05, 8), o));
  // Block matching not clearly convex (3 se): no pass on its word.
  EXPECT_FALSE(relief_is_convex(relief(0.01, 0.03, 0.05, 3), o));
  // Without the photometric fit only the first rule applies (relief_m is block matching's).
  HeadDetection block_only = relief(0.05, 0.01, 0.05, 5);
  block_only.relief_photometric = false;
  EXPECT_TRUE(relief_is_convex(block_only, o));
  block_only.relief_t = 2;
  EXPECT_FALSE(relief_is_convex(block_only, o));
}

// With the right image the relief comes from the photometric surface fit: the person's head is
// clearly convex, the poster is not, on the SAD engine's disparity (not the exact one).
TEST(HeadLocator, PhotometricReliefSeparatesHeadAndPosterOnMeasuredDisparity) {
  const SyntheticScene s = render_scene(person_and_poster(), textures());
  DisparityOptions d;
  d.max_disparity = 64;
  d.block = 9;
  const cv::Mat disparity = DisparityEngine(d).compute(s.left, s.right).disparity;
  HeadLocatorOptions o;
  o.keep_rejected = true;
  o.unreliable_left_px = d.max_disparity;
  const HeadLocatorResult r =
      HeadLocator(s.rig, o).locate(s.left, disparity, rule_skin(s.left), s.right);
  ASSERT_EQ(r.heads.size(), 1u);
  const HeadDetection& head = r.heads[0];
  EXPECT_TRUE(head.relief_photometric);
  EXPECT_GT(head.relief_t, o.min_relief_t);
  EXPECT_GT(head.relief_m, 0.03);
  EXPECT_LT(cv::norm(head.center_left - s.heads[0].center_left), 0.1);
  // A wrong right image is an error naming it.
  EXPECT_THROW(HeadLocator(s.rig, o).locate(s.left, disparity, rule_skin(s.left),
                                            s.right(cv::Rect(0, 0, 320, 240)).clone()),
               Error);
}

}  // namespace
}  // namespace headloc
