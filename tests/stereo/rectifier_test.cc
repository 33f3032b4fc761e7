#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/rectifier.h"

namespace headloc {
namespace {

const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/";

TEST(Rectifier, IdentityRigLeavesImagesUnchanged) {
  const cv::Mat left = load_image(kData + "cones/im2.png");
  const Rig rig = make_rectified_rig(left.size(), 400, {left.cols / 2.0, left.rows / 2.0}, 0.1);
  const Rectifier rectifier(rig);
  cv::Mat l, r;
  rectifier.rectify(left, left, l, r);
  EXPECT_EQ(cv::norm(l, left, cv::NORM_INF), 0.0);
}

TEST(Rectifier, MapsRawEpipolarLinesToRows) {
  // A rig with a rotated right camera and distortion: a 3D point's raw projections, rectified
  // with R1/P1 and R2/P2, land on the same row.
  Rig rig;
  rig.image_size = {640, 480};
  rig.K1 = cv::Matx33d(520, 0, 318, 0, 522, 243, 0, 0, 1);
  rig.K2 = cv::Matx33d(515, 0, 325, 0, 517, 236, 0, 0, 1);
  rig.D1 = (cv::Mat_<double>(1, 5) << -0.2, 0.05, 0.001, -0.0005, 0);
  rig.D2 = (cv::Mat_<double>(1, 5) << -0.18, 0.04, -0.001, 0.0003, 0);
  cv::Matx33d r;
  cv::Rodrigues(cv::Vec3d(0.01, -0.02, 0.005), r);
  rig.R = r;
  rig.T = cv::Vec3d(-0.12, 0.002, 0.001);
  cv::Mat r1, r2, p1, p2, q;
  cv::stereoRectify(cv::Mat(rig.K1), rig.D1, cv::Mat(rig.K2), rig.D2, rig.image_size,
                    cv::Mat(rig.R), cv::Mat(rig.T), r1, r2, p1, p2, q, cv::CALIB_ZERO_DISPARITY, 0);
  rig.R1 = cv::Matx33d(r1.ptr<double>());
  rig.R2 = cv::Matx33d(r2.ptr<double>());
  rig.P1 = cv::Matx34d(p1.ptr<double>());
  rig.P2 = cv::Matx34d(p2.ptr<double>());
  rig.Q = cv::Matx44d(q.ptr<double>());
  const Rectifier rectifier(rig);
  // Render a white dot in each raw image at the projection of a 3D point, rectify, compare rows.
  const cv::Vec3d p_left(0.3, -0.2, 2.5);
  std::vector<cv::Point2d> raw_l, raw_r;
  cv::projectPoints(std::vector<cv::Point3d>{cv::Point3d(p_left)}, cv::Vec3d(0, 0, 0),
                    cv::Vec3d(0, 0, 0), cv::Mat(rig.K1), rig.D1, raw_l);
  cv::Vec3d rvec;
  cv::Rodrigues(cv::Mat(rig.R), rvec);
  cv::projectPoints(std::vector<cv::Point3d>{cv::Point3d(p_left)}, rvec, rig.T, cv::Mat(rig.K2),
                    rig.D2, raw_r);
  cv::Mat l(480, 640, CV_8UC1, cv::Scalar(0)), rr(480, 640, CV_8UC1, cv::Scalar(0));
  cv::circle(l, raw_l[0], 3, cv::Scalar(255), cv::FILLED);
  cv::circle(rr, raw_r[0], 3, cv::Scalar(255), cv::FILLED);
  cv::Mat lo, ro;
  rectifier.rectify(l, rr, lo, ro);
  const cv::Moments ml = cv::moments(lo, false), mr = cv::moments(ro, false);
  ASSERT_GT(ml.m00, 0);
  ASSERT_GT(mr.m00, 0);
  EXPECT_NEAR(ml.m01 / ml.m00, mr.m01 / mr.m00, 0.3);
}

TEST(Rectifier, RejectsImagesOfAnotherSize) {
  const Rig rig = make_rectified_rig({640, 480}, 400, {320, 240}, 0.1);
  const Rectifier rectifier(rig);
  const cv::Mat small(240, 320, CV_8UC1, cv::Scalar(0));
  cv::Mat a, b;
  try {
    rectifier.rectify(small, small, a, b);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("640x480"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("320x240"), std::string::npos);
  }
}

}  // namespace
}  // namespace headloc
