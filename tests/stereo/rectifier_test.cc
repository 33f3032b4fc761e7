#include <cmath>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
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

// A rig with a rotated right camera and distortion.
Rig distorted_rig() {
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
  return rig;
}

TEST(Rectifier, MapsRawEpipolarLinesToRows) {
  // A 3D point's raw projections, rectified with R1/P1 and R2/P2, land on the same row.
  const Rig rig = distorted_rig();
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

// rectify_colour_and_grey against its reference, rectify() in colour and then cvtColor: the left
// outputs are the same bytes; the right grey (converted before the remap) is within 2 grey levels
// (the rounding of remap and cvtColor taken in the other order), on all but a few pixels the
// same, and the same bytes under the identity maps of an already rectified rig.
TEST(Rectifier, ColourAndGreyMatchesTheColourRectificationConverted) {
  const cv::Mat raw_left = load_image(kData + "cones/im2.png");
  const cv::Mat raw_right = load_image(kData + "cones/im6.png");
  ASSERT_EQ(raw_left.type(), CV_8UC3);
  cv::Mat left_size, right_size;
  cv::resize(raw_left, left_size, {640, 480});
  cv::resize(raw_right, right_size, {640, 480});
  for (const bool identity : {false, true}) {
    const Rig rig =
        identity ? make_rectified_rig({640, 480}, 520, {320, 240}, 0.12) : distorted_rig();
    Rectifier rectifier(rig);
    cv::Mat l, r, lg, rg;
    rectifier.rectify(left_size, right_size, l, r);
    cv::cvtColor(l, lg, cv::COLOR_BGR2GRAY);
    cv::cvtColor(r, rg, cv::COLOR_BGR2GRAY);
    cv::Mat colour, left_grey, right_grey;
    for (int repeat = 0; repeat < 2; ++repeat)  // the second call reuses the buffers
      rectifier.rectify_colour_and_grey(left_size, right_size, colour, left_grey, right_grey);
    EXPECT_EQ(cv::norm(colour, l, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(left_grey, lg, cv::NORM_INF), 0.0);
    ASSERT_EQ(right_grey.type(), CV_8UC1);
    const double max_diff = cv::norm(right_grey, rg, cv::NORM_INF);
    cv::Mat diff;
    cv::absdiff(right_grey, rg, diff);
    const double share = cv::countNonZero(diff) / static_cast<double>(diff.total());
    if (identity) {
      EXPECT_EQ(max_diff, 0.0);
    } else {
      EXPECT_LE(max_diff, 2.0);
      EXPECT_LT(share, 0.35);
      EXPECT_LT(cv::mean(diff)[0], 0.35);
    }
    std::cout << (identity ? "identity" : "distorted") << " rig: right grey differs on "
              << share * 100 << "% of the pixels, by at most " << max_diff << "\n";
  }
}

// What the right grey's rounding does to the disparity (the monitor's prefilter, shift 3):
// Cones through a rig with lens distortion, matched from rectify() + cvtColor and from
// rectify_colour_and_grey.
TEST(Rectifier, GreyFirstRightChangesTheDisparityOnFewPixels) {
  cv::Mat left_size, right_size;
  cv::resize(load_image(kData + "cones/im2.png"), left_size, {640, 480});
  cv::resize(load_image(kData + "cones/im6.png"), right_size, {640, 480});
  // Both cameras with the same mild barrel distortion and no rotation, so that Cones' rows stay
  // matched; every output pixel is interpolated.
  Rig rig = make_rectified_rig({640, 480}, 520, {320, 240}, 0.12);
  rig.D1 = (cv::Mat_<double>(1, 5) << -0.05, 0.01, 0, 0, 0);
  rig.D2 = rig.D1.clone();
  Rectifier rectifier(rig);
  cv::Mat l, r, lg, rg, colour, left_grey, right_grey;
  rectifier.rectify(left_size, right_size, l, r);
  cv::cvtColor(l, lg, cv::COLOR_BGR2GRAY);
  cv::cvtColor(r, rg, cv::COLOR_BGR2GRAY);
  rectifier.rectify_colour_and_grey(left_size, right_size, colour, left_grey, right_grey);
  DisparityOptions o;
  o.max_disparity = 96;  // Cones' disparities, scaled to 640 px wide
  o.prefilter_shift = 3;
  DisparityEngine a(o), b(o);
  const DisparityResult& ref = a.compute(lg, rg);
  const DisparityResult& got = b.compute(left_grey, right_grey);
  int measured = 0, validity_differs = 0, differs = 0, differs_1px = 0;
  for (int y = 0; y < ref.measured.rows; ++y)
    for (int x = 0; x < ref.measured.cols; ++x) {
      const float d0 = ref.measured.at<float>(y, x), d1 = got.measured.at<float>(y, x);
      const bool v0 = std::isfinite(d0), v1 = std::isfinite(d1);
      measured += v0 ? 1 : 0;
      if (v0 != v1) {
        ++validity_differs;
      } else if (v0) {
        differs += d0 != d1 ? 1 : 0;
        differs_1px += std::abs(d0 - d1) > 1.0f ? 1 : 0;
      }
    }
  const double n = static_cast<double>(ref.measured.total());
  std::cout << "measured " << 100 * measured / n << "%; validity differs on "
            << 100 * validity_differs / n << "%, the value on " << 100 * differs / n
            << "%, by more than 1 px on " << 100 * differs_1px / n << "% of the pixels\n";
  ASSERT_GT(measured, n / 4);
  EXPECT_LT(validity_differs, n * 0.015);
  EXPECT_LT(differs_1px, n * 0.001);
}

// The pass-through of an already rectified rig is the remap's own result: both paths, on colour
// and grey pairs with every grey level, give the same bytes; a rig with distortion or rotation
// (or a principal point moved by a fraction of a pixel) is remapped.
TEST(Rectifier, IdentityMapsPassThroughWithTheRemapsBytes) {
  const cv::Size size(97, 61);  // odd: no row or column is special
  const Rig rig = make_rectified_rig(size, 300, {48, 30}, 0.1);
  const Rectifier fast(rig), reference(rig, true);
  EXPECT_TRUE(fast.passes_through());
  EXPECT_FALSE(reference.passes_through());
  cv::RNG rng(5);
  for (const int type : {CV_8UC3, CV_8UC1}) {
    cv::Mat left(size, type), right(size, type);
    rng.fill(left, cv::RNG::UNIFORM, 0, 256);
    rng.fill(right, cv::RNG::UNIFORM, 0, 256);
    cv::Mat fl, fr, rl, rr;
    fast.rectify(left, right, fl, fr);
    reference.rectify(left, right, rl, rr);
    EXPECT_EQ(cv::norm(fl, rl, cv::NORM_INF), 0.0) << type;
    EXPECT_EQ(cv::norm(fr, rr, cv::NORM_INF), 0.0) << type;
    Rectifier fast2(rig), reference2(rig, true);
    cv::Mat fc, fg, fgr, rc, rg, rgr;
    fast2.rectify_colour_and_grey(left, right, fc, fg, fgr);
    reference2.rectify_colour_and_grey(left, right, rc, rg, rgr);
    EXPECT_EQ(cv::norm(fc, rc, cv::NORM_INF), 0.0) << type;
    EXPECT_EQ(cv::norm(fg, rg, cv::NORM_INF), 0.0) << type;
    EXPECT_EQ(cv::norm(fgr, rgr, cv::NORM_INF), 0.0) << type;
    EXPECT_EQ(fgr.type(), CV_8UC1);
    // The outputs are the rectifier's own buffers, not views of the input.
    EXPECT_NE(fc.data, left.data);
    EXPECT_NE(fl.data, left.data);
  }
  EXPECT_FALSE(Rectifier(distorted_rig()).passes_through());
  Rig shifted = rig;
  shifted.P1(0, 2) += 0.25;  // a quarter pixel: the maps have a fraction
  EXPECT_FALSE(Rectifier(shifted).passes_through());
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
