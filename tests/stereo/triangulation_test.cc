#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/triangulation.h"

namespace headloc {
namespace {

constexpr double kTolM = 1e-9;

cv::Point2d project(const cv::Matx34d& p, const cv::Vec3d& x) {
  const cv::Vec3d m = p * cv::Vec4d(x[0], x[1], x[2], 1.0);
  return {m[0] / m[2], m[1] / m[2]};
}

TEST(Triangulation, RectifiedRoundTrip) {
  const Rig rig = make_rectified_rig({640, 480}, 500.0, {320, 240}, 0.12);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.5, 1.5), z(0.8, 6.0);
  for (int i = 0; i < 100; ++i) {
    const cv::Vec3d p(u(rng), u(rng), z(rng));
    const cv::Point2d l = project(rig.P1, p), r = project(rig.P2, p);
    EXPECT_NEAR(l.y, r.y, 1e-9);
    const double d = l.x - r.x;
    EXPECT_NEAR(depth_from_disparity(rig, d), p[2], kTolM);
    EXPECT_NEAR(disparity_from_depth(rig, p[2]), d, 1e-9);
    const cv::Vec3d q = point_from_disparity(rig, l.x, l.y, d);
    EXPECT_NEAR(cv::norm(q - p), 0.0, 1e-9);
    // Least squares over both views (eqs. 2-5) gives the same point.
    const cv::Vec3d t = triangulate({rig.P1, rig.P2}, {l, r});
    EXPECT_NEAR(cv::norm(t - p), 0.0, 1e-9);
  }
}

TEST(Triangulation, ThreeNoisyViewsBeatTwo) {
  // Three general cameras; noise on the pixels. More views give a smaller error on average.
  const cv::Matx33d k(600, 0, 320, 0, 600, 240, 0, 0, 1);
  const auto camera = [&](double tx, double ry) {
    const cv::Matx33d r(std::cos(ry), 0, std::sin(ry), 0, 1, 0, -std::sin(ry), 0, std::cos(ry));
    cv::Matx34d rt;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) rt(i, j) = r(i, j);
      rt(i, 3) = i == 0 ? tx : 0.0;
    }
    return k * rt;
  };
  const std::vector<cv::Matx34d> cams = {camera(0, 0), camera(-0.2, 0.05), camera(0.2, -0.05)};
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.5);
  double err2 = 0, err3 = 0;
  for (int i = 0; i < 300; ++i) {
    const cv::Vec3d p(0.1 * (i % 7 - 3), 0.1 * (i % 5 - 2), 3.0 + 0.01 * i);
    std::vector<cv::Point2d> m;
    for (const auto& c : cams) m.push_back(project(c, p) + cv::Point2d(noise(rng), noise(rng)));
    err2 += cv::norm(triangulate({cams[0], cams[1]}, {m[0], m[1]}) - p);
    err3 += cv::norm(triangulate(cams, m) - p);
  }
  EXPECT_LT(err3, err2);
}

TEST(Triangulation, RejectsTooFewViews) {
  EXPECT_THROW(triangulate({cv::Matx34d::eye()}, {cv::Point2d(1, 1)}), Error);
}

TEST(Triangulation, InvalidDisparityGivesNoPoint) {
  const Rig rig = make_rectified_rig({64, 48}, 50.0, {32, 24}, 0.1);
  cv::Mat d(48, 64, CV_32FC1, cv::Scalar(kInvalidDisparity));
  d.at<float>(10, 20) = 5.0f;
  const cv::Mat pts = points_from_disparity(rig, d);
  EXPECT_FLOAT_EQ(pts.at<cv::Vec3f>(10, 20)[2], 1.0f);
  EXPECT_TRUE(std::isnan(pts.at<cv::Vec3f>(0, 0)[2]));
}

}  // namespace
}  // namespace headloc
