#include "headloc/testing/sensor_effects.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "headloc/core/error.h"
#include "headloc/core/stats.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

const cv::Size kSize{640, 480};
constexpr double kFocal = 480.0;

Rig rig() { return make_rectified_rig(kSize, kFocal, {319.5, 239.5}, 0.12); }

StereoPair same(const cv::Mat& image) { return {image.clone(), image.clone(), {}, {}}; }

cv::Mat flat(double level) { return cv::Mat(kSize, CV_8UC3, cv::Scalar::all(level)); }

// A band-limited random texture (for matching and compression tests).
cv::Mat texture(std::uint64_t seed) {
  cv::Mat noise(kSize / 4, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat big;
  cv::resize(noise, big, kSize, 0, 0, cv::INTER_CUBIC);
  return big;
}

const SyntheticScene& scene() {
  static const SyntheticScene s = [] {
    const SyntheticTextures t =
        load_synthetic_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
    SyntheticSceneOptions o;
    o.noise_sigma = 0;
    SyntheticPerson p;
    p.floor_xy_m = {0.2, 3.0};
    o.people.push_back(p);
    o.boxes.push_back(SyntheticBox{});
    return render_scene(o, t);
  }();
  return s;
}

double psnr(const cv::Mat& a, const cv::Mat& b) { return cv::PSNR(a, b); }

// Median vertical and horizontal offset (right - left, horizontal relative to the true disparity)
// of corner matches tracked from left to right, started at the true disparity.
cv::Point2d match_offset(const cv::Mat& left, const cv::Mat& right, const cv::Mat& disparity) {
  cv::Mat gl, gr;
  cv::cvtColor(left, gl, cv::COLOR_BGR2GRAY);
  cv::cvtColor(right, gr, cv::COLOR_BGR2GRAY);
  std::vector<cv::Point2f> pl, pr;
  cv::goodFeaturesToTrack(gl, pl, 600, 0.01, 8, cv::noArray(), 5);
  std::vector<cv::Point2f> start;
  std::vector<cv::Point2f> kept;
  for (const cv::Point2f& p : pl) {
    const float d = disparity.at<float>(cvRound(p.y), cvRound(p.x));
    if (!std::isfinite(d) || p.x - d < 20 || p.x > kSize.width - 20 || p.y < 20 ||
        p.y > kSize.height - 20) {
      continue;
    }
    kept.push_back(p);
    start.emplace_back(p.x - d, p.y);
  }
  pr = start;
  std::vector<std::uint8_t> status;
  std::vector<float> err;
  cv::calcOpticalFlowPyrLK(gl, gr, kept, pr, status, err, {15, 15}, 1,
                           {cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-4},
                           cv::OPTFLOW_USE_INITIAL_FLOW);
  std::vector<double> dy, dx;
  for (size_t i = 0; i < kept.size(); ++i) {
    if (!status[i] || cv::norm(pr[i] - start[i]) > 3) continue;
    dy.push_back(pr[i].y - kept[i].y);
    dx.push_back(pr[i].x - start[i].x);
  }
  EXPECT_GT(dy.size(), 100u);
  return {median(dx), median(dy)};
}

// Intensity-weighted centroid of a grey image.
cv::Point2d centroid(const cv::Mat& bgr) {
  cv::Mat g;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  const cv::Moments m = cv::moments(g);
  return {m.m10 / m.m00, m.m01 / m.m00};
}

TEST(SensorEffects, DefaultsChangeNothing) {
  const SensorEffects e;
  EXPECT_TRUE(e.is_identity());
  const cv::Mat t = texture(1);
  const SensorEffectsResult r = apply_sensor_effects(same(t), rig(), e, 7);
  EXPECT_EQ(cv::norm(r.left, t, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(r.right, t, cv::NORM_INF), 0);
  EXPECT_FALSE(realistic_sensor_effects(1).is_identity());
}

TEST(SensorEffects, DeterministicForASeed) {
  const SyntheticScene& s = scene();
  const StereoPair pair{s.left, s.right, {}, {}};
  const SensorEffects e = realistic_sensor_effects(3);
  EXPECT_NO_THROW(e.validate());
  const SensorEffectsResult a = apply_sensor_effects(pair, s.rig, e, 11);
  const SensorEffectsResult b = apply_sensor_effects(pair, s.rig, e, 11);
  const SensorEffectsResult c = apply_sensor_effects(pair, s.rig, e, 12);
  EXPECT_EQ(cv::norm(a.left, b.left, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.right, b.right, cv::NORM_INF), 0);
  EXPECT_GT(cv::norm(a.left, c.left, cv::NORM_L1), 0);  // the noise follows the seed
  // The presets differ by seed, and stay inside the ranges.
  const SensorEffects e2 = realistic_sensor_effects(4);
  EXPECT_NE(e.lens.k1, e2.lens.k1);
  for (std::uint64_t k = 0; k < 50; ++k) EXPECT_NO_THROW(realistic_sensor_effects(k).validate());
}

void expect_option_error(SensorEffects e, const std::string& field) {
  try {
    e.validate();
    ADD_FAILURE() << "no error for " << field;
  } catch (const OptionError& err) {
    EXPECT_NE(std::string(err.what()).find(field), std::string::npos) << err.what();
  }
}

TEST(SensorEffects, OptionsOutOfRangeThrow) {
  SensorEffects e;
  e.lens.vertical_offset_px = 0.7;
  expect_option_error(e, "lens.vertical_offset_px = 0.7");
  e = {};
  e.lens.rotation_error_deg[2] = -0.2;
  expect_option_error(e, "lens.rotation_error_deg[2] = -0.2");
  e = {};
  e.right_camera.gain = 5;
  expect_option_error(e, "right_camera.gain = 5");
  e = {};
  e.left_camera.white_balance[1] = 0.1;
  expect_option_error(e, "left_camera.white_balance[1]");
  e = {};
  e.lens.calibrated_distortion = 2.5;
  expect_option_error(e, "lens.calibrated_distortion = 2.5");
  e = {};
  e.jpeg_quality = 101;
  expect_option_error(e, "jpeg_quality = 101");
  e = {};
  e.noise.shot = -1;
  expect_option_error(e, "noise.shot");
  e = {};
  e.lighting.exposure_ms = 50;  // longer than a frame at 30 fps
  expect_option_error(e, "lighting.exposure_ms = 50");
  e = {};
  e.cover.camera = Camera::kBoth;
  expect_option_error(e, "cover.camera");
  e = {};
  e.bump.axis = {0, 0, 0};
  expect_option_error(e, "bump.axis");
  e = {};
  e.bump.angle_deg = 12;
  expect_option_error(e, "bump.angle_deg = 12");
  e = {};
  e.motion_blur.length_px = std::nan("");
  expect_option_error(e, "motion_blur.length_px");
  // Bad images name the image.
  StereoPair bad = same(texture(1));
  bad.right = cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(0));
  try {
    apply_sensor_effects(bad, rig(), SensorEffects{}, 1);
    ADD_FAILURE();
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("right is 320x240"), std::string::npos) << err.what();
  }
  bad.right = texture(2);
  bad.moving_left = cv::Mat(kSize, CV_32F, 0.0f);
  EXPECT_THROW(apply_sensor_effects(bad, rig(), SensorEffects{}, 1), Error);
}

// Variance of a flat patch = gain * shot * mean + gain^2 * read^2 (linear light: gamma 1).
TEST(SensorEffects, NoiseVarianceGrowsWithBrightnessAsConfigured) {
  constexpr double kRelTol = 0.08;
  for (const double gain : {1.0, 2.0}) {
    SensorEffects e;
    e.gamma = 1.0;
    e.noise.shot = 0.5;
    e.noise.read_sigma = 2.0;
    e.left_camera.gain = gain;
    std::vector<double> vars;
    for (const double level : {10.0, 40.0, 100.0}) {
      const SensorEffectsResult r = apply_sensor_effects(same(flat(level)), rig(), e, 5);
      cv::Scalar mean, sd;
      cv::meanStdDev(r.left.reshape(1), mean, sd);
      const double expected = gain * e.noise.shot * gain * level +
                              gain * gain * e.noise.read_sigma * e.noise.read_sigma;
      // Rounding to 8 bits adds 1/12 of a level squared.
      EXPECT_NEAR(sd[0] * sd[0], expected + 1.0 / 12, kRelTol * expected)
          << "level " << level << " gain " << gain;
      EXPECT_NEAR(mean[0], gain * level, 0.2);
      vars.push_back(sd[0] * sd[0]);
    }
    EXPECT_LT(vars[0], vars[1]);
    EXPECT_LT(vars[1], vars[2]);
  }
}

TEST(SensorEffects, ExposureGainWhiteBalanceAndVignetting) {
  SensorEffects e;
  e.right_camera.exposure = 1.2;
  e.right_camera.gain = 1.1;
  e.right_camera.white_balance = {0.9, 1.0, 1.15};
  const SensorEffectsResult r = apply_sensor_effects(same(flat(100)), rig(), e, 1);
  const cv::Scalar m = cv::mean(r.right);
  // Gamma-encoded output: 100 * (exposure * gain * wb)^(1 / 2.2).
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(m[k], 100 * std::pow(1.32 * e.right_camera.white_balance[k], 1 / 2.2), 0.6) << k;
  }
  EXPECT_NEAR(cv::mean(r.left)[0], 100, 1e-9);  // the left camera untouched

  SensorEffects v;
  v.gamma = 1.0;
  v.left_camera.vignetting = 0.4;
  const SensorEffectsResult w = apply_sensor_effects(same(flat(200)), rig(), v, 1);
  const double centre = cv::mean(w.left(cv::Rect(315, 235, 10, 10)))[0];
  const double corner = w.left.at<cv::Vec3b>(0, 0)[1];
  EXPECT_NEAR(centre, 200, 1.0);
  EXPECT_NEAR(corner / centre, 0.6, 0.01);
}

// Lens distortion rectified with a believed calibration: rows off by the configured offset, by
// f tan(angle) for a pitch error, and no offset when the calibration is right.
TEST(SensorEffects, VerticalMisalignmentOfMatchesEqualsConfiguredOffset) {
  constexpr double kTolPx = 0.1;
  const SyntheticScene& s = scene();
  const StereoPair pair{s.left, s.right, {}, {}};
  SensorEffects e;
  e.lens.enabled = true;
  const cv::Point2d exact = match_offset(s.left, s.right, s.disparity);
  EXPECT_NEAR(exact.y, 0, 0.05);
  const SensorEffectsResult right_rig = apply_sensor_effects(pair, s.rig, e, 1);
  EXPECT_NEAR(match_offset(right_rig.left, right_rig.right, s.disparity).y, 0, kTolPx);
  // The distortion is undone by the rectification: the image is what the ideal camera saw, blurred
  // by two bilinear resamplings (the photo textures are sharp: about 28 dB).
  EXPECT_GT(psnr(right_rig.left(cv::Rect(40, 40, 560, 400)), s.left(cv::Rect(40, 40, 560, 400))),
            26);
  for (const double offset : {0.5, -0.3}) {
    e.lens.vertical_offset_px = offset;
    const SensorEffectsResult r = apply_sensor_effects(pair, s.rig, e, 1);
    EXPECT_NEAR(match_offset(r.left, r.right, s.disparity).y, offset, kTolPx) << offset;
  }
  e.lens.vertical_offset_px = 0;
  e.lens.rotation_error_deg = {0.1, 0, 0};  // pitch: rows up by f tan(0.1 deg) = 0.84 px
  const SensorEffectsResult pitch = apply_sensor_effects(pair, s.rig, e, 1);
  EXPECT_NEAR(match_offset(pitch.left, pitch.right, s.disparity).y,
              -s.rig.focal_px() * std::tan(0.1 * CV_PI / 180), kTolPx);
  e.lens.rotation_error_deg = {0, 0.1, 0};  // yaw: a disparity bias, rows unchanged
  const SensorEffectsResult yaw = apply_sensor_effects(pair, s.rig, e, 1);
  const cv::Point2d o = match_offset(yaw.left, yaw.right, s.disparity);
  EXPECT_NEAR(o.y, 0, kTolPx);
  EXPECT_NEAR(std::abs(o.x), s.rig.focal_px() * std::tan(0.1 * CV_PI / 180), 2 * kTolPx);
}

// Rectified as if there were no distortion, a dot off-centre appears where the lens puts it:
// K (x (1 + k1 r^2 + k2 r^4) + tangential terms), the Brown-Conrady model OpenCV calibrates.
TEST(SensorEffects, LensDistortsByTheConfiguredCoefficients) {
  constexpr double kTolPx = 0.1;
  const cv::Point2d at(500, 380);
  cv::Mat dot = flat(0);
  cv::circle(dot, at, 3, cv::Scalar::all(255), cv::FILLED, cv::LINE_AA);
  cv::GaussianBlur(dot, dot, {}, 1.5);
  const cv::Point2d before = centroid(dot);
  SensorEffects e;
  e.lens.enabled = true;
  e.lens.calibrated_distortion = 0.0;
  const LensEffect& l = e.lens;
  const double x = (before.x - 319.5) / kFocal, y = (before.y - 239.5) / kFocal;
  const double r2 = x * x + y * y, radial = 1 + l.k1 * r2 + l.k2 * r2 * r2 + l.k3 * r2 * r2 * r2;
  const double xd = x * radial + 2 * l.p1 * x * y + l.p2 * (r2 + 2 * x * x);
  const double yd = y * radial + l.p1 * (r2 + 2 * y * y) + 2 * l.p2 * x * y;
  const SensorEffectsResult r = apply_sensor_effects(same(dot), rig(), e, 1);
  const cv::Point2d after = centroid(r.left);
  EXPECT_NEAR(after.x, 319.5 + kFocal * xd, kTolPx);
  EXPECT_NEAR(after.y, 239.5 + kFocal * yd, kTolPx);
  EXPECT_GT(cv::norm(after - before), 5);  // barrel distortion: pulled towards the centre
  // The right lens has right_scale times the coefficients.
  const double xr = x * (1 + l.right_scale * (l.k1 * r2 + l.k2 * r2 * r2)) +
                    l.right_scale * (2 * l.p1 * x * y + l.p2 * (r2 + 2 * x * x));
  EXPECT_NEAR(centroid(r.right).x, 319.5 + kFocal * xr, kTolPx);
  // Calibrated right, the rectification puts it back.
  e.lens.calibrated_distortion = 1.0;
  const cv::Point2d back = centroid(apply_sensor_effects(same(dot), rig(), e, 1).left);
  EXPECT_NEAR(back.x, before.x, kTolPx);
  EXPECT_NEAR(back.y, before.y, kTolPx);
}

TEST(SensorEffects, BumpWarpMovesAFeatureByTheExpectedPixels) {
  constexpr double kTolPx = 0.1;
  cv::Mat dot = flat(0);
  cv::circle(dot, {320, 240}, 4, cv::Scalar::all(255), cv::FILLED, cv::LINE_AA);
  cv::GaussianBlur(dot, dot, {}, 2.0);
  const cv::Point2d before = centroid(dot);
  SensorEffects e;
  e.bump.camera = Camera::kRight;
  e.bump.from_frame = 5;
  e.bump.axis = {0, 1, 0};
  e.bump.angle_deg = 1.0;
  e.frame_index = 4;
  SensorEffectsResult r = apply_sensor_effects(same(dot), rig(), e, 1);
  EXPECT_EQ(cv::norm(r.right, dot, cv::NORM_INF), 0);  // not yet bumped
  e.frame_index = 5;
  r = apply_sensor_effects(same(dot), rig(), e, 1);
  EXPECT_EQ(cv::norm(r.left, dot, cv::NORM_INF), 0);  // the left camera stays
  const cv::Point2d after = centroid(r.right);
  EXPECT_NEAR(after.x - before.x, kFocal * std::tan(CV_PI / 180), kTolPx);
  EXPECT_NEAR(after.y - before.y, 0, kTolPx);
  // A pitch bump of 2 degrees moves it down by f tan(2 deg), as K R K^-1 says.
  e.bump.axis = {-1, 0, 0};
  e.bump.angle_deg = 2.0;
  r = apply_sensor_effects(same(dot), rig(), e, 1);
  const cv::Matx33d H = bump_homography(e.bump, rig().K1, 5);
  const cv::Vec3d p = H * cv::Vec3d(before.x, before.y, 1);
  EXPECT_NEAR(centroid(r.right).y, p[1] / p[2], kTolPx);
  EXPECT_NEAR(p[1] / p[2] - before.y, kFocal * std::tan(2 * CV_PI / 180), 0.05);
}

TEST(SensorEffects, BayerDemosaicKeepsMeanColour) {
  SensorEffects e;
  e.bayer = true;
  const cv::Mat tinted(kSize, CV_8UC3, cv::Scalar(40, 120, 200));
  const SensorEffectsResult flat_r = apply_sensor_effects(same(tinted), rig(), e, 1);
  // Inside the border that the demosaicing extrapolates.
  EXPECT_LE(cv::norm(flat_r.left(cv::Rect(2, 2, 636, 476)), tinted(cv::Rect(2, 2, 636, 476)),
                     cv::NORM_INF),
            1);
  const SyntheticScene& s = scene();
  for (const int algorithm : {0, 1, 2}) {
    e.bayer_algorithm = algorithm;
    const SensorEffectsResult r = apply_sensor_effects({s.left, s.right, {}, {}}, s.rig, e, 1);
    const cv::Scalar a = cv::mean(r.left), b = cv::mean(s.left);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(a[k], b[k], 1.5) << "channel " << k;
    EXPECT_GT(cv::norm(r.left, s.left, cv::NORM_L1), 0);  // it did change the image
  }
}

TEST(SensorEffects, JpegChangesTheImageByABoundedPsnr) {
  const SyntheticScene& s = scene();
  const StereoPair pair{s.left, s.right, {}, {}};
  SensorEffects e;
  e.jpeg_quality = 90;
  const double p90 = psnr(apply_sensor_effects(pair, s.rig, e, 1).left, s.left);
  e.jpeg_quality = 30;
  const double p30 = psnr(apply_sensor_effects(pair, s.rig, e, 1).left, s.left);
  // The rendered photo textures are sharp and colourful (4:2:0 chroma): about 30 and 24 dB.
  EXPECT_GT(p90, 28);
  EXPECT_LT(p90, 60);  // changed
  EXPECT_GT(p30, 22);
  EXPECT_LT(p30, p90 - 2);
}

TEST(SensorEffects, LightingStepFlickerAndDrift) {
  LightingEffect l;
  l.step_frame = 10;
  l.step = -0.4;
  EXPECT_DOUBLE_EQ(lighting_gain(l, 9 / 30.0), 1.0);
  EXPECT_DOUBLE_EQ(lighting_gain(l, 10 / 30.0), 0.6);
  l = {};
  l.flicker_depth = 0.5;
  l.exposure_ms = 10.0;  // one whole flicker period: it averages out
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(lighting_gain(l, k / 30.0), 1.0, 1e-9);
  l.exposure_ms = 2.0;  // short exposure: 100 Hz against 30 fps repeats every 3 frames
  std::vector<double> g;
  for (int k = 0; k < 6; ++k) g.push_back(lighting_gain(l, k / 30.0));
  EXPECT_GT(std::abs(g[0] - g[1]), 0.1);
  EXPECT_GT(std::abs(g[1] - g[2]), 0.1);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(g[k], g[k + 3], 1e-9);
  const double w = 2 * CV_PI * 100, T = 0.002;
  EXPECT_NEAR(g[1], 1 + 0.5 * (std::sin(w * (1 / 30.0 + T)) - std::sin(w / 30.0)) / (w * T), 1e-12);
  l = {};
  l.drift_amplitude = 0.2;
  l.drift_period_s = 20;
  EXPECT_NEAR(lighting_gain(l, 5.0), 1.2, 1e-12);
  // The image follows the light (gamma 1: linearly), both cameras alike.
  SensorEffects e;
  e.gamma = 1.0;
  e.lighting.step_frame = 3;
  e.lighting.step = 0.4;
  e.frame_index = 3;
  const SensorEffectsResult r = apply_sensor_effects(same(flat(100)), rig(), e, 1);
  EXPECT_NEAR(cv::mean(r.left)[0], 140, 0.5);
  EXPECT_NEAR(cv::mean(r.right)[0], 140, 0.5);
  EXPECT_DOUBLE_EQ(r.light_gain, 1.4);
  // Flicker with a rolling shutter: bands (rows differ), steady light: none.
  e = {};
  e.lighting.flicker_depth = 0.5;
  e.lighting.exposure_ms = 2.0;
  e.rolling_shutter.readout_ms = 30;
  const SensorEffectsResult banded = apply_sensor_effects(same(flat(100)), rig(), e, 1);
  cv::Mat rows;
  cv::reduce(banded.left.reshape(1, kSize.height), rows, 1, cv::REDUCE_AVG, CV_64F);
  double lo = 0, hi = 0;
  cv::minMaxLoc(rows, &lo, &hi);
  EXPECT_GT(hi - lo, 20);
}

// Effects that map each value by camera, row and channel (the lighting families' light, exposure,
// white balance, gain) as a table: byte for byte apply_sensor_effects' images, on a textured pair
// and at a width under 256 (two probes); anything position-dependent or noisy is no table.
TEST(SensorEffects, ARowToneMapGivesTheEffectsImagesByteForByte) {
  std::vector<SensorEffects> tables(4);
  tables[0].lighting.step_frame = 3;  // a light step, as lights_step
  tables[0].lighting.step = 0.4;
  tables[0].frame_index = 5;
  tables[1].lighting.flicker_depth = 0.25;  // 100 Hz flicker in rolling-shutter bands
  tables[1].lighting.exposure_ms = 2.0;
  tables[1].rolling_shutter.readout_ms = 30;
  tables[1].frame_index = 7;
  tables[2].lighting.drift_amplitude = 0.45;  // exposure drift
  tables[2].frame_index = 250;
  tables[3].left_camera.exposure = 1.3;  // the camera response, per camera and channel
  tables[3].right_camera.gain = 0.8;
  tables[3].right_camera.white_balance = {1.1, 1.0, 0.9};
  tables[3].lighting.step_frame = 0;
  tables[3].lighting.step = -0.4;
  const StereoPair pair{texture(5), texture(6), {}, {}};
  for (std::size_t i = 0; i < tables.size(); ++i) {
    const SensorEffects& e = tables[i];
    const std::optional<RowToneMap> map = row_tone_map(rig(), e);
    ASSERT_TRUE(map) << i;
    const SensorEffectsResult want = apply_sensor_effects(pair, rig(), e, 11);
    cv::Mat l = pair.left.clone(), r = pair.right.clone();
    map->apply(l, r);
    EXPECT_EQ(cv::norm(l, want.left, cv::NORM_INF), 0.0) << i;
    EXPECT_EQ(cv::norm(r, want.right, cv::NORM_INF), 0.0) << i;
    EXPECT_GT(cv::norm(l, pair.left, cv::NORM_INF), 10.0) << i;  // it did change the images
  }
  // Narrower than 256 levels: two probes.
  const Rig narrow = make_rectified_rig({160, 120}, 120.0, {79.5, 59.5}, 0.12);
  const cv::Mat small_l = texture(7)(cv::Rect(0, 0, 160, 120)).clone();
  const cv::Mat small_r = texture(8)(cv::Rect(0, 0, 160, 120)).clone();
  const std::optional<RowToneMap> map = row_tone_map(narrow, tables[1]);
  ASSERT_TRUE(map);
  const SensorEffectsResult want =
      apply_sensor_effects({small_l, small_r, {}, {}}, narrow, tables[1], 3);
  cv::Mat l = small_l.clone(), r = small_r.clone();
  map->apply(l, r);
  EXPECT_EQ(cv::norm(l, want.left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(r, want.right, cv::NORM_INF), 0.0);
  cv::Mat big = pair.left.clone();
  EXPECT_THROW(map->apply(big, r), Error);  // not of the map's size
  // No table: vignetting, a cover, noise, the lens, a bump, Bayer, JPEG, a shear, motion blur.
  std::vector<SensorEffects> none(9, tables[0]);
  none[0].left_camera.vignetting = 0.3;
  none[1].cover.share = 0.2;
  none[2].noise.read_sigma = 1.0;
  none[3].lens.enabled = true;
  none[4].bump.from_frame = 0;
  none[4].bump.angle_deg = 1.0;
  none[5].bayer = true;
  none[6].jpeg_quality = 90;
  none[7].rolling_shutter.readout_ms = 30;
  none[7].rolling_shutter.velocity_px_s = {40, 0};
  none[8].motion_blur.length_px = 3;
  for (std::size_t i = 0; i < none.size(); ++i) EXPECT_FALSE(row_tone_map(rig(), none[i])) << i;
}

TEST(SensorEffects, LensCoverDarkensTheConfiguredShareOfOneCamera) {
  SensorEffects e;
  e.gamma = 1.0;
  e.cover.camera = Camera::kLeft;
  e.cover.share = 0.25;
  e.cover.center = {0.5, 0.5};
  e.cover.blur_px = 10;
  const cv::Mat grey = flat(180);
  const SensorEffectsResult r = apply_sensor_effects(same(grey), rig(), e, 1);
  cv::Mat g;
  cv::cvtColor(r.left, g, cv::COLOR_BGR2GRAY);
  // Darker than half the cover's opacity: inside the ellipse before its edge was blurred.
  const double half = 180 * (1 - e.cover.opacity / 2) + 25 * e.cover.opacity / 2;
  const double dark = cv::countNonZero(g < half) / static_cast<double>(g.total());
  EXPECT_NEAR(dark, 0.25, 0.02);
  EXPECT_LT(cv::mean(r.left(cv::Rect(310, 230, 20, 20)))[0], 60);
  EXPECT_EQ(cv::norm(r.right, grey, cv::NORM_INF), 0);
}

// A vertical edge: rolling shutter shears it by velocity * readout over the frame; only the
// moving pixels move when a mask is given. The edge is a linear ramp (0 to 200 over 20 px), which
// bilinear resampling moves without bias.
TEST(SensorEffects, RollingShutterShearsRowsAndMotionBlurSmearsAlongItsDirection) {
  // 8-bit rounding of the ramp (10 levels per px) moves a crossing by up to 0.05 px.
  constexpr double kShiftTolPx = 0.1;
  cv::Mat edge = flat(0);
  edge(cv::Rect(330, 0, 310, 480)).setTo(cv::Scalar::all(200));
  for (int u = 310; u < 330; ++u) edge.col(u).setTo(cv::Scalar::all(10 * (u - 310)));
  const auto edge_x = [](const cv::Mat& img, int row) {
    // Sub-pixel position where the row crosses level 100.
    const cv::Vec3b* p = img.ptr<cv::Vec3b>(row);
    for (int u = 1; u < img.cols; ++u) {
      if (p[u][0] >= 100 && p[u - 1][0] < 100) {
        return u - 1 + (100.0 - p[u - 1][0]) / (p[u][0] - p[u - 1][0]);
      }
    }
    return -1.0;
  };
  SensorEffects e;
  e.rolling_shutter.readout_ms = 30;
  e.rolling_shutter.velocity_px_s = {1000, 0};
  const SensorEffectsResult r = apply_sensor_effects(same(edge), rig(), e, 1);
  const double x0 = edge_x(edge, 240);
  EXPECT_NEAR(edge_x(r.left, 240) - x0, 0, kShiftTolPx);                 // the middle row
  EXPECT_NEAR(edge_x(r.left, 0) - x0, 1000 * 0.03 * -0.5, kShiftTolPx);  // the top row, read early
  EXPECT_NEAR(edge_x(r.left, 479) - x0, 1000 * 0.03 * 239.0 / 480, kShiftTolPx);
  StereoPair masked = same(edge);
  masked.moving_left = cv::Mat(kSize, CV_8UC1, cv::Scalar(0));
  masked.moving_left(cv::Rect(0, 400, 640, 80)).setTo(255);
  const SensorEffectsResult m = apply_sensor_effects(masked, rig(), e, 1);
  EXPECT_NEAR(edge_x(m.left, 0) - x0, 0, kShiftTolPx);  // static part
  EXPECT_NEAR(edge_x(m.left, 460) - x0, 1000 * 0.03 * 220.0 / 480, kShiftTolPx);
  EXPECT_NEAR(edge_x(m.right, 0) - x0, 1000 * 0.03 * -0.5, kShiftTolPx);  // no mask: all moves

  SensorEffects b;
  b.motion_blur.length_px = 10;
  edge = flat(0);
  edge(cv::Rect(320, 0, 320, 480)).setTo(cv::Scalar::all(200));
  const SensorEffectsResult h = apply_sensor_effects(same(edge), rig(), b, 1);
  // A box of length L: the 10%-90% rise takes 0.8 L.
  const cv::Vec3b* row = h.left.ptr<cv::Vec3b>(240);
  int rise = 0;
  for (int u = 0; u < kSize.width; ++u) rise += row[u][0] > 20 && row[u][0] < 180;
  EXPECT_NEAR(rise, 8, 1);
  b.motion_blur.angle_deg = 90;  // along the edge: it stays sharp
  const SensorEffectsResult v = apply_sensor_effects(same(edge), rig(), b, 1);
  EXPECT_LE(
      cv::norm(v.left(cv::Rect(0, 20, 640, 440)), edge(cv::Rect(0, 20, 640, 440)), cv::NORM_INF),
      1);
}

}  // namespace
}  // namespace headloc
