#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/calib3d.hpp>

#include "headloc/calib/calibrate_files.h"
#include "headloc/calib/rectification.h"
#include "headloc/calib/stereo_calibration.h"
#include "headloc/calib/synthetic.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr double kRelativeTol = 0.005;  // focal lengths and baseline within 0.5 %
constexpr double kNoisePx = 0.2;        // corner noise, px
constexpr double kRmsTol = 0.05;        // |rms - noise| bound, px
constexpr double kEpipolarTol = 0.05;   // epipolar rms after rectification beyond noise, px
constexpr double kSigmaBound = 4.0;     // true value within this many reported sigmas

struct Fixture {
  SyntheticRig rig;
  BoardSpec board = parse_board("9x6", 0.03);
  std::vector<StereoView> views;
};

Fixture make_fixture(std::uint64_t seed, int n = 15) {
  Fixture f;
  cv::Rodrigues(cv::Vec3d(0.01, -0.02, 0.005), f.rig.R);
  SyntheticViewOptions o;
  o.views = n;
  o.noise_px = kNoisePx;
  o.seed = seed;
  f.views = make_synthetic_views(f.rig, f.board, o);
  return f;
}

TEST(SyntheticCalibration, RecoversFocalLengthsAndBaseline) {
  const Fixture f = make_fixture(7);
  ASSERT_EQ(f.views.size(), 15u);
  const auto r = calibrate_stereo(f.views, f.board, f.rig.image_size);
  for (const auto& [est, truth] :
       {std::pair{r.K1(0, 0), f.rig.K1(0, 0)}, std::pair{r.K1(1, 1), f.rig.K1(1, 1)},
        std::pair{r.K2(0, 0), f.rig.K2(0, 0)}, std::pair{r.K2(1, 1), f.rig.K2(1, 1)},
        std::pair{cv::norm(r.T), cv::norm(f.rig.T)}})
    EXPECT_NEAR(est / truth, 1.0, kRelativeTol) << est << " vs " << truth;
  // Gaussian noise of sigma per coordinate: per-point rms = sigma sqrt(2).
  EXPECT_NEAR(r.rms_px, kNoisePx * std::sqrt(2.0), kRmsTol);
  EXPECT_EQ(r.used_view_count(), 15);  // uniform noise: no outliers
  ASSERT_TRUE(r.uncertainty.has_value());
  const auto& u = *r.uncertainty;
  EXPECT_GT(u.left.fx, 0);
  EXPECT_LT(std::abs(r.K1(0, 0) - f.rig.K1(0, 0)), kSigmaBound * u.left.fx);
  EXPECT_LT(std::abs(r.K2(1, 2) - f.rig.K2(1, 2)), kSigmaBound * u.right.cy);
  EXPECT_LT(std::abs(cv::norm(r.T) - cv::norm(f.rig.T)), kSigmaBound * u.baseline_m);
}

TEST(SyntheticCalibration, OutlierViewIsDroppedAndSaysWhy) {
  Fixture f = make_fixture(11, 8);
  // Shift the right corners of view 4 by 3 px: a board that moved between the two exposures.
  for (auto& p : f.views[4].right) p.x += 3.0f;
  StereoCalibrationOptions o;
  o.compute_uncertainty = false;
  const auto r = calibrate_stereo(f.views, f.board, f.rig.image_size, o);
  EXPECT_FALSE(r.views[4].used);
  EXPECT_NE(r.views[4].reason.find("median view rms"), std::string::npos);
  // Each camera alone fits the shifted view: the reason points at the moved board.
  EXPECT_NE(r.views[4].reason.find("the board probably moved"), std::string::npos)
      << r.views[4].reason;
  EXPECT_LT(r.views[4].mono_rms_px, r.views[4].rms_px / 2);
  EXPECT_EQ(r.used_view_count(), 7);
  EXPECT_NEAR(r.rms_px, kNoisePx * std::sqrt(2.0), kRmsTol);

  StereoCalibrationOptions keep = o;
  keep.drop_outliers = false;
  const auto k = calibrate_stereo(f.views, f.board, f.rig.image_size, keep);
  EXPECT_EQ(k.used_view_count(), 8);
  EXPECT_GT(k.rms_px, r.rms_px);
}

TEST(SyntheticCalibration, FixedTermsStayZero) {
  Fixture f = make_fixture(3, 8);
  f.rig.D1 = f.rig.D2 = cv::Vec<double, 5>(-0.2, 0.05, 0, 0, 0);
  SyntheticViewOptions o;
  o.views = 8;
  o.noise_px = kNoisePx;
  f.views = make_synthetic_views(f.rig, f.board, o);
  StereoCalibrationOptions opt;
  opt.free_k3 = opt.free_p1 = opt.free_p2 = false;
  const auto r = calibrate_stereo(f.views, f.board, f.rig.image_size, opt);
  for (int i : {2, 3, 4}) {
    EXPECT_EQ(r.D1.at<double>(i), 0.0);
    EXPECT_EQ(r.D2.at<double>(i), 0.0);
  }
  ASSERT_TRUE(r.uncertainty.has_value());
  EXPECT_EQ(r.uncertainty->left.distortion[4], 0.0);
  EXPECT_GT(r.uncertainty->left.distortion[0], 0.0);
}

TEST(SyntheticCalibration, FusielloAndOpenCVRectifyEquallyWell) {
  const Fixture f = make_fixture(5, 8);
  StereoCalibrationOptions o;
  o.compute_uncertainty = false;
  const auto r = calibrate_stereo(f.views, f.board, f.rig.image_size, o);
  const Rig fus = make_rig(r, RectificationMethod::kFusiello);
  const Rig ocv = make_rig(r, RectificationMethod::kOpenCV);
  const EpipolarError ef = epipolar_error(fus, f.views);
  const EpipolarError eo = epipolar_error(ocv, f.views);
  // Noise of sigma per coordinate gives a vertical difference of sigma sqrt(2).
  EXPECT_LT(ef.rms_px, kNoisePx * std::sqrt(2.0) + kEpipolarTol);
  EXPECT_LT(eo.rms_px, kNoisePx * std::sqrt(2.0) + kEpipolarTol);
  EXPECT_NEAR(fus.baseline_m(), cv::norm(r.T), 1e-9);
  EXPECT_NEAR(ocv.baseline_m(), cv::norm(r.T), 1e-9);
  // Both put the x axis on the baseline: the rectified frames differ by a rotation about x.
  const cv::Vec3d x = fus.R1 * ocv.R1.t() * cv::Vec3d(1, 0, 0);
  EXPECT_NEAR(x[0], 1.0, 1e-9);
  write_rig(fus, std::string(HEADLOC_BINARY_DIR) + "/calib_synthetic_rig.yml");  // validates
  const Rig back = read_rig(std::string(HEADLOC_BINARY_DIR) + "/calib_synthetic_rig.yml");
  EXPECT_NEAR(back.focal_px(), fus.focal_px(), 1e-9);
  EXPECT_NEAR(back.baseline_m(), fus.baseline_m(), 1e-12);
}

TEST(SyntheticCalibration, SwappedCamerasAreAnErrorThatSaysSo) {
  Fixture f = make_fixture(9, 6);
  DetectedViews detected;
  detected.image_size = f.rig.image_size;
  for (const auto& v : f.views) {
    detected.views.push_back({v.index, v.right, v.left});  // right images given as left
    detected.pairs.push_back({v.index, "r.png", "l.png"});
  }
  StereoCalibrationOptions o;
  o.compute_uncertainty = false;
  try {
    calibrate_views(detected, f.board, o, RectificationMethod::kFusiello);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("the left and right images are swapped"),
              std::string::npos)
        << e.what();
  }
}

TEST(SyntheticCalibration, TooFewViewsIsAnError) {
  const Fixture f = make_fixture(2, 2);
  try {
    calibrate_stereo(f.views, f.board, f.rig.image_size);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("needs at least 3 views"), std::string::npos) << e.what();
  }
}

TEST(StereoCalibrationOptions, ValidateNamesTheField) {
  StereoCalibrationOptions o;
  o.outlier_factor = 0.5;
  EXPECT_THROW(o.validate(), OptionError);
  try {
    o.validate();
  } catch (const OptionError& e) {
    EXPECT_STREQ(e.what(), "calibration.outlier_factor = 0.500000: expected > 1");
  }
}

}  // namespace
}  // namespace headloc
