// The pose features on hand-made disparity maps: window placement, face normalisation, borders,
// the measured mask, and the errors users see.
#include "headloc/pose/pose_features.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kTol = 1e-4;

PoseCamera camera() {
  PoseCamera c;
  c.focal_px = 500;
  c.principal_px = {160, 120};
  c.baseline_m = 0.1;
  return c;
}

// Disparity of the plane Z = z0 + slope_x * X (a face turned about the vertical) seen by camera().
cv::Mat plane(double z0, double slope_x, cv::Size size = {320, 240}) {
  const PoseCamera c = camera();
  cv::Mat d(size, CV_32F);
  for (int v = 0; v < size.height; ++v) {
    for (int u = 0; u < size.width; ++u) {
      // Z = z0 + s X, X = (u - cx) Z / f  ->  Z = z0 / (1 - s (u - cx) / f)
      const double z = z0 / (1.0 - slope_x * (u - c.principal_px.x) / c.focal_px);
      d.at<float>(v, u) = static_cast<float>(c.focal_px * c.baseline_m / z);
    }
  }
  return d;
}

TEST(PoseFeatures, CountsFollowTheOptions) {
  PoseFeatureOptions o;
  EXPECT_EQ(pose_depth_feature_count(o), 100);  // (12 - 2)^2
  EXPECT_EQ(pose_intensity_feature_count(o), 0);
  o.intensity = true;
  EXPECT_EQ(pose_intensity_feature_count(o), 324);
  EXPECT_EQ(pose_feature_count(o), 424);
  o.hog_size = 64;
  o.hog_cells = 8;
  EXPECT_EQ(pose_intensity_feature_count(o), 1764);  // 7 x 7 blocks of 4 cells of 9 bins
  o.hog_size = 16;
  EXPECT_THROW(o.validate(), OptionError);  // 2-pixel cells
  o.hog_size = 64;
  o.hog_cells = 6;
  EXPECT_THROW(o.validate(), OptionError);
  o.hog_size = 32;
  o.hog_cells = 2;  // one block of 2 x 2 cells of 16 px (the coarsest, docs/pose.md)
  EXPECT_NO_THROW(o.validate());
  EXPECT_EQ(pose_intensity_feature_count(o), 36);
  o.hog_size = 64;
  o.hog_cells = 4;
  o.grid = 8;
  o.border = 2;
  EXPECT_EQ(pose_depth_feature_count(o), 16);
}

TEST(PoseFeatures, FlatFaceIsZeroAndTheWindowScalesWithDepth) {
  PoseFeatureOptions o;
  for (double z : {1.0, 2.0, 4.0}) {
    const auto f = extract_pose_features(plane(z, 0.0), {}, {}, camera(), {0, 0, z}, o);
    ASSERT_TRUE(f) << z;
    EXPECT_NEAR(f->reference_depth_m, z, 1e-3 * z);
    EXPECT_NEAR(f->measured_share, 1.0, 0.05);
    const int side = static_cast<int>(std::lround(o.window_m * 500 / z));
    EXPECT_EQ(f->window.width, side);
    EXPECT_NEAR(f->window.x + f->window.width / 2.0, 160, 1.0);
    for (int k = 0; k < f->values.cols; ++k) EXPECT_NEAR(f->values.at<float>(k), 0.f, kTol);
  }
}

TEST(PoseFeatures, TurnedFaceGivesAColumnGradientOfTheRightSignAtEveryDistance) {
  // The right half of the image (+x) farther: columns increase, rows are all alike.
  PoseFeatureOptions o;
  const int inner = o.grid - 2 * o.border;
  std::vector<float> first_cell;
  for (double z : {1.0, 3.0}) {
    const auto f = extract_pose_features(plane(z, 0.5), {}, {}, camera(), {0, 0, z}, o);
    ASSERT_TRUE(f);
    const cv::Mat cells = f->values.reshape(1, inner);
    EXPECT_LT(cells.at<float>(0, 0), -0.2f);
    EXPECT_GT(cells.at<float>(0, inner - 1), 0.2f);
    for (int r = 1; r < inner; ++r) {
      EXPECT_NEAR(cells.at<float>(r, 3), cells.at<float>(0, 3), kTol);
    }
    first_cell.push_back(cells.at<float>(0, 0));
  }
  // Metric normalisation: the same turn gives about the same values at 1 and 3 m (up to the
  // pixel grid: at 3 m a cell is 3.6 px wide, so its centre moves by up to half a pixel).
  constexpr float kQuantisation = 0.04f;
  EXPECT_NEAR(first_cell[0], first_cell[1], kQuantisation);
}

TEST(PoseFeatures, BackgroundAndUnmeasuredCellsAreFarAndTheMaskIsRespected) {
  PoseFeatureOptions o;
  cv::Mat d = plane(2.0, 0.0);
  // Left third of the window: background 3 m behind (clipped to +1).
  const int side = static_cast<int>(std::lround(o.window_m * 500 / 2.0));
  const int x0 = 160 - side / 2;
  d(cv::Rect(0, 0, x0 + side / 3, 240)).setTo(500 * 0.1 / 5.0);
  auto f = extract_pose_features(d, {}, {}, camera(), {0, 0, 2.0}, o);
  ASSERT_TRUE(f);
  EXPECT_DOUBLE_EQ(static_cast<double>(f->values.at<float>(0)), 1.0);
  EXPECT_NEAR(f->values.at<float>(9), 0.f, kTol);
  // The same pixels unmeasured (mask 0) or +inf: cells without a measurement read +1 as well,
  // and the measured share drops.
  cv::Mat measured(d.size(), CV_8U, cv::Scalar(255));
  measured(cv::Rect(0, 0, x0 + side / 3, 240)).setTo(0);
  cv::Mat flat = plane(2.0, 0.0);
  f = extract_pose_features(flat, measured, {}, camera(), {0, 0, 2.0}, o);
  ASSERT_TRUE(f);
  EXPECT_DOUBLE_EQ(static_cast<double>(f->values.at<float>(0)), 1.0);
  EXPECT_LT(f->measured_share, 0.8);
  flat.setTo(static_cast<double>(kInf), measured == 0);
  const auto g = extract_pose_features(flat, {}, {}, camera(), {0, 0, 2.0}, o);
  ASSERT_TRUE(g);
  EXPECT_EQ(cv::norm(f->values, g->values, cv::NORM_INF), 0.0);
}

TEST(PoseFeatures, NoFeaturesOutsideTheImageOrWithoutDepth) {
  PoseFeatureOptions o;
  const cv::Mat d = plane(2.0, 0.0);
  EXPECT_FALSE(extract_pose_features(d, {}, {}, camera(), {5, 0, 2.0}, o));   // far right
  EXPECT_FALSE(extract_pose_features(d, {}, {}, camera(), {0, 0, -1.0}, o));  // behind
  cv::Mat none(d.size(), CV_32F, cv::Scalar(static_cast<double>(kInf)));
  EXPECT_FALSE(extract_pose_features(none, {}, {}, camera(), {0, 0, 2.0}, o));
  // Depth 1 m off the given centre: no reference depth near it.
  EXPECT_FALSE(extract_pose_features(d, {}, {}, camera(), {0, 0, 3.0}, o));
}

TEST(PoseFeatures, IntensityHistogramsAreAppendedAndDependOnTheImage) {
  PoseFeatureOptions o;
  o.intensity = true;
  const cv::Mat d = plane(1.5, 0.0);
  cv::Mat left(d.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  cv::rectangle(left, {150, 100, 40, 40}, {220, 220, 220}, -1);
  const auto f = extract_pose_features(d, {}, left, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(f);
  ASSERT_EQ(f->values.cols, 424);
  const cv::Mat hog = f->values.colRange(100, 424);
  EXPECT_GT(cv::norm(hog), 0.1);
  cv::Mat grey;
  cv::cvtColor(left, grey, cv::COLOR_BGR2GRAY);
  const auto g = extract_pose_features(d, {}, grey, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(g);
  EXPECT_LT(cv::norm(f->values, g->values, cv::NORM_INF), 1e-6);
}

// The mirror scores (symmetry): 25 values after the HOG, standardised, lowest at the axis about
// which the window's grey is symmetric, which moves with the pattern (as the nose line moves
// with the yaw); another contrast of the same pattern gives the same scores.
TEST(PoseFeatures, MirrorScoresAreLowestAtTheAxisOfSymmetry) {
  PoseFeatureOptions o;
  o.intensity = true;
  o.symmetry = true;
  EXPECT_EQ(pose_symmetry_feature_count(o), 25);
  EXPECT_EQ(pose_intensity_feature_count(o), 324 + 25);
  const cv::Mat d = plane(1.5, 0.0);
  const double side = o.window_m * camera().focal_px / 1.5;  // 86.7 px -> 32 px
  const auto lowest = [&](double axis_small, double contrast) {
    // A bright ridge on a bowl, symmetric about the image column of small column axis_small
    // (the axis between pixels axis_small - 1 and axis_small of the 32 px window).
    const double ua = camera().principal_px.x - side / 2 + axis_small * side / 32 - 0.5;
    cv::Mat left(d.size(), CV_8UC1);
    for (int u = 0; u < left.cols; ++u) {
      const double x = (u - ua) / side;
      const double g = 40 + contrast * (std::exp(-x * x / 0.004) + 3 * x * x);
      left.col(u).setTo(static_cast<int>(std::lround(std::clamp(g, 0.0, 255.0))));
    }
    const auto f = extract_pose_features(d, {}, left, camera(), {0, 0, 1.5}, o);
    EXPECT_TRUE(f);
    if (!f) return std::pair<int, cv::Mat>{-1, cv::Mat()};
    EXPECT_EQ(f->values.cols, 100 + 324 + 25);
    const cv::Mat sym = f->values.colRange(100 + 324, 100 + 349).clone();
    cv::Scalar mean, sd;
    cv::meanStdDev(sym, mean, sd);
    EXPECT_NEAR(mean[0], 0.0, 1e-4);
    EXPECT_NEAR(sd[0], 1.0, 1e-3);
    cv::Point at;
    cv::minMaxLoc(sym, nullptr, nullptr, &at);
    return std::pair<int, cv::Mat>{at.x + 4, sym};  // index 0 is the axis at column 4
  };
  EXPECT_NEAR(lowest(16, 120).first, 16, 1);
  EXPECT_NEAR(lowest(22, 120).first, 22, 1);
  EXPECT_NEAR(lowest(11, 120).first, 11, 1);
  const auto strong = lowest(16, 120), weak = lowest(16, 60);
  EXPECT_EQ(strong.first, weak.first);
  EXPECT_LT(cv::norm(strong.second, weak.second, cv::NORM_INF), 0.5);
  o.intensity = false;
  EXPECT_THROW(o.validate(), OptionError);  // symmetry needs the grey window
}

// hog_cells 2: one block over the window, 36 values after the depth cells, from the same image.
// pixels: the 32 x 32 grey window itself after the depth cells, standardised per window (so the
// same pattern at another contrast gives the same values, a flat window all 0); the bright square
// is in the middle of the window, brighter than its surround.
TEST(PoseFeatures, PixelsAreTheStandardisedGreyWindow) {
  PoseFeatureOptions o;
  o.intensity = true;
  o.pixels = true;
  EXPECT_EQ(pose_intensity_feature_count(o), 1024);
  const cv::Mat d = plane(1.5, 0.0);
  cv::Mat left(d.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  cv::rectangle(left, {145, 105, 30, 30}, {220, 220, 220}, -1);
  const auto f = extract_pose_features(d, {}, left, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(f);
  ASSERT_EQ(f->values.cols, 100 + 1024);
  const cv::Mat px = f->values.colRange(100, 1124);
  cv::Scalar mean, sd;
  cv::meanStdDev(px, mean, sd);
  EXPECT_NEAR(mean[0], 0.0, 1e-4);
  EXPECT_NEAR(sd[0], 1.0, 1e-3);
  EXPECT_GT(px.at<float>(0, 16 * 32 + 16), 1.0f);  // the square, at the window's middle
  EXPECT_LT(px.at<float>(0, 0), 0.0f);             // the surround, in its corner
  cv::Mat dimmer(d.size(), CV_8UC3, cv::Scalar(60, 60, 60));
  cv::rectangle(dimmer, {145, 105, 30, 30}, {190, 190, 190}, -1);
  const auto g = extract_pose_features(d, {}, dimmer, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(g);
  EXPECT_LT(cv::norm(px, g->values.colRange(100, 1124), cv::NORM_INF), 0.05);
  const cv::Mat flat(d.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  const auto h = extract_pose_features(d, {}, flat, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(h);
  EXPECT_EQ(cv::norm(h->values.colRange(100, 1124), cv::NORM_INF), 0.0);
  o.symmetry = true;
  EXPECT_THROW(o.validate(), OptionError);
  o.symmetry = false;
  o.intensity = false;
  EXPECT_THROW(o.validate(), OptionError);
}

TEST(PoseFeatures, CoarsestHistogramsAreOneBlock) {
  PoseFeatureOptions o;
  o.intensity = true;
  o.hog_cells = 2;
  const cv::Mat d = plane(1.5, 0.0);
  cv::Mat left(d.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  cv::rectangle(left, {150, 100, 40, 40}, {220, 220, 220}, -1);
  const auto f = extract_pose_features(d, {}, left, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(f);
  ASSERT_EQ(f->values.cols, 136);
  EXPECT_GT(cv::norm(f->values.colRange(100, 136)), 0.1);
  const cv::Mat flat(d.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  const auto g = extract_pose_features(d, {}, flat, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(g);
  EXPECT_GT(cv::norm(f->values.colRange(100, 136), g->values.colRange(100, 136)), 0.1);
}

TEST(PoseFeatures, MaskedHistogramsIgnoreTheBackgroundTexture) {
  // A face plane at 1.5 m in the middle of the window, a wall at 3 m around it; two different
  // wall textures. With hog_mask the histograms do not see the wall; without they do.
  PoseFeatureOptions o;
  o.intensity = true;
  cv::Mat d = plane(3.0, 0.0);
  const cv::Rect face(135, 95, 50, 50);  // the window is 0.26 m * 500 / 1.5 = 87 px around 160,120
  plane(1.5, 0.0)(face).copyTo(d(face));
  cv::Mat wall_a(d.size(), CV_8UC1), wall_b(d.size(), CV_8UC1);
  cv::randu(wall_a, 0, 255);
  cv::randu(wall_b, 0, 255);
  for (cv::Mat* w : {&wall_a, &wall_b}) {
    (*w)(face).setTo(120);
    cv::rectangle(*w, {150, 105, 20, 10}, 200, -1);  // something on the face
  }
  const auto unmasked_a = extract_pose_features(d, {}, wall_a, camera(), {0, 0, 1.5}, o);
  const auto unmasked_b = extract_pose_features(d, {}, wall_b, camera(), {0, 0, 1.5}, o);
  o.hog_mask = true;
  const auto masked_a = extract_pose_features(d, {}, wall_a, camera(), {0, 0, 1.5}, o);
  const auto masked_b = extract_pose_features(d, {}, wall_b, camera(), {0, 0, 1.5}, o);
  ASSERT_TRUE(unmasked_a && unmasked_b && masked_a && masked_b);
  EXPECT_GT(cv::norm(unmasked_a->values, unmasked_b->values, cv::NORM_INF), 0.05);
  EXPECT_LT(cv::norm(masked_a->values, masked_b->values, cv::NORM_INF), 1e-6);
  EXPECT_GT(cv::norm(masked_a->values.colRange(100, 424)), 0.1);  // the face's edges remain
}

TEST(PoseFeatures, ErrorsNameTheProblem) {
  PoseFeatureOptions o;
  o.border = 6;
  try {
    o.validate();
    FAIL();
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("border = 6"), std::string::npos) << e.what();
  }
  o = {};
  EXPECT_THROW(extract_pose_features(cv::Mat(10, 10, CV_8U), {}, {}, camera(), {0, 0, 1}, o),
               Error);
  o.intensity = true;
  EXPECT_THROW(extract_pose_features(plane(1, 0), {}, {}, camera(), {0, 0, 1}, o), Error);
}

}  // namespace
}  // namespace headloc
