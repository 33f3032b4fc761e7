#include "headloc/head/surface_fit.h"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr int kW = 200, kH = 120;
const cv::Point2d kCentre(120, 60);
constexpr double kRx = 30, kRy = 36;

// A band-limited analytic texture (a sum of random plane waves up to 0.7 rad/px, like the
// detail of a face photo), so that both views can be sampled exactly at any sub-pixel position
// (cv::remap quantises positions to 1/32 px, too coarse for these tests).
struct Texture {
  struct Wave {
    double kx, ky, phase, amplitude;
  };
  std::vector<Wave> waves;
  explicit Texture(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> freq(-0.7, 0.7), phase(0, 6.283), amp(4, 14);
    for (int i = 0; i < 24; ++i) waves.push_back({freq(rng), freq(rng), phase(rng), amp(rng)});
  }
  double operator()(double x, double y) const {
    double s = 128;
    for (const Wave& w : waves) s += w.amplitude * std::sin(w.kx * x + w.ky * y + w.phase);
    return s;
  }
};

double model(const double c[4], double u, double v) {
  const double du = (u - kCentre.x) / kRx, dv = (v - kCentre.y) / kRy;
  return c[0] + c[1] * du + c[2] * dv + c[3] * (du * du + dv * dv);
}

cv::Mat to_8bit(const cv::Mat& f) {
  cv::Mat out;
  f.convertTo(out, CV_8U);
  return out;
}

cv::Mat left_view(const Texture& t) {
  cv::Mat f(kH, kW, CV_32F);
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) f.at<float>(v, u) = static_cast<float>(t(u, v));
  }
  return to_8bit(f);
}

// The right view of a surface with disparity model(c): right(x, v) = gain left(u, v) + bias where
// x = u - d(u, v), solved for u by fixed-point iteration (d varies slowly).
cv::Mat right_view(const Texture& t, const double c[4], double gain, double bias) {
  cv::Mat f(kH, kW, CV_32F);
  for (int v = 0; v < kH; ++v) {
    for (int x = 0; x < kW; ++x) {
      double u = x + c[0];
      for (int it = 0; it < 30; ++it) u = x + model(c, u, v);
      f.at<float>(v, x) = static_cast<float>(gain * t(u, v) + bias);
    }
  }
  return to_8bit(f);
}

std::vector<cv::Point> ellipse_pixels(double radius) {
  std::vector<cv::Point> px;
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const double du = (u - kCentre.x) / kRx, dv = (v - kCentre.y) / kRy;
      if (du * du + dv * dv <= radius * radius) px.emplace_back(u, v);
    }
  }
  return px;
}

TEST(SurfaceFit, RecoversACurvedSurfaceFromAnOffStart) {
  const double truth[4] = {20.3, 0.4, -0.2, -0.35};  // a head: disparity falls to the rim
  const Texture tex(1);
  const cv::Mat left = left_view(tex);
  const cv::Mat right = right_view(tex, truth, 1.0, 0.0);
  const double start[4] = {20.9, 0.0, 0.0, 0.0};  // block matching: the integer part, flat
  const SurfaceFit fit =
      fit_disparity_surface(left, right, ellipse_pixels(0.95), kCentre, kRx, kRy, start);
  ASSERT_TRUE(fit.ok);
  EXPECT_TRUE(fit.converged);
  EXPECT_NEAR(fit.coef[0], truth[0], 0.03);
  EXPECT_NEAR(fit.coef[1], truth[1], 0.03);
  EXPECT_NEAR(fit.coef[2], truth[2], 0.03);
  EXPECT_NEAR(fit.coef[3], truth[3], 0.03);
  EXPECT_GT(-fit.coef[3] / fit.k_se, 10.0);               // clearly significant
  EXPECT_LE(fit.pixels, SurfaceFitOptions{}.max_pixels);  // ~3300 pixels, subsampled evenly
  EXPECT_GT(fit.pixels, SurfaceFitOptions{}.max_pixels / 2);
}

TEST(SurfaceFit, AFlatBoardHasNoSignificantCurvatureDespiteGainAndOffset) {
  const double truth[4] = {12.6, -0.8, 0.3, 0.0};
  const Texture tex(2);
  const cv::Mat left = left_view(tex);
  // The right camera is darker and offset, with sensor noise.
  cv::Mat right = right_view(tex, truth, 0.8, 12.0);
  cv::Mat noise(right.size(), CV_8S);
  cv::randn(noise, 0, 1.5);
  cv::Mat noisy;
  cv::add(right, noise, noisy, cv::noArray(), CV_8U);
  const double start[4] = {13.0, 0.0, 0.0, 0.0};
  const SurfaceFit fit =
      fit_disparity_surface(left, noisy, ellipse_pixels(0.95), kCentre, kRx, kRy, start);
  ASSERT_TRUE(fit.ok);
  EXPECT_NEAR(fit.coef[0], truth[0], 0.05);
  EXPECT_NEAR(fit.coef[3], 0.0, 0.05);
  EXPECT_NEAR(fit.gain, 1 / 0.8, 0.05);  // left = gain right + bias
  EXPECT_LT(std::abs(fit.coef[3] / fit.k_se), 2.0) << fit.coef[3] / fit.k_se;
}

TEST(SurfaceFit, ColourImagesGiveTheSameFitAsGrey) {
  const double truth[4] = {15.2, 0.0, 0.0, -0.3};
  const Texture tex(3);
  const cv::Mat left = left_view(tex);
  const cv::Mat right = right_view(tex, truth, 1.0, 0.0);
  cv::Mat left_bgr, right_bgr;
  cv::cvtColor(left, left_bgr, cv::COLOR_GRAY2BGR);
  cv::cvtColor(right, right_bgr, cv::COLOR_GRAY2BGR);
  const double start[4] = {15.0, 0, 0, 0};
  const auto px = ellipse_pixels(0.9);
  const SurfaceFit grey = fit_disparity_surface(left, right, px, kCentre, kRx, kRy, start);
  const SurfaceFit colour =
      fit_disparity_surface(left_bgr, right_bgr, px, kCentre, kRx, kRy, start);
  ASSERT_TRUE(grey.ok);
  ASSERT_TRUE(colour.ok);
  EXPECT_NEAR(grey.coef[3], colour.coef[3], 1e-6);
  EXPECT_NEAR(grey.coef[3], truth[3], 0.03);
}

TEST(SurfaceFit, BadInputFailsWithoutThrowing) {
  const cv::Mat left = left_view(Texture(4));
  const double start[4] = {10, 0, 0, 0};
  const auto px = ellipse_pixels(0.95);
  // Too few pixels.
  EXPECT_FALSE(fit_disparity_surface(left, left, std::vector<cv::Point>(px.begin(), px.begin() + 5),
                                     kCentre, kRx, kRy, start)
                   .ok);
  // A pixel outside the image.
  std::vector<cv::Point> outside = px;
  outside.emplace_back(kW + 3, 5);
  EXPECT_FALSE(fit_disparity_surface(left, left, outside, kCentre, kRx, kRy, start).ok);
  // Different sizes, zero radius.
  EXPECT_FALSE(fit_disparity_surface(left, left(cv::Rect(0, 0, 100, 100)).clone(), px, kCentre, kRx,
                                     kRy, start)
                   .ok);
  EXPECT_FALSE(fit_disparity_surface(left, left, px, kCentre, 0, kRy, start).ok);
  // A textureless surface is a singular system, not a made-up relief.
  const cv::Mat flat(kH, kW, CV_8U, cv::Scalar(128));
  EXPECT_FALSE(fit_disparity_surface(flat, flat, px, kCentre, kRx, kRy, start).ok);
  // A start whose disparity takes every match out of the image.
  const double far_start[4] = {500, 0, 0, 0};
  EXPECT_FALSE(fit_disparity_surface(left, left, px, kCentre, kRx, kRy, far_start).ok);
}

TEST(SurfaceFitOptions, ValidateNamesTheField) {
  SurfaceFitOptions o;
  EXPECT_NO_THROW(o.validate());
  o.max_iterations = 0;
  EXPECT_THROW(o.validate(), OptionError);
  o = {};
  o.huber_k = -1;
  try {
    o.validate();
    FAIL() << "expected OptionError";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("huber_k"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace headloc
