// The locator's faster measurement and search paths against their plain references, bit for bit
// (head_kernels.h, head_stages.h, silhouette.h): order statistics, the small median, next_up, the
// inside-window correlation, the photometric fit's residuals (AVX2 and dispatched), and
// measure_centre / measure_relief on disparity fields with holes, non-finite values and boxes at
// the image border.
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "headloc/core/rig.h"
#include "headloc/head/head_kernels.h"
#include "headloc/head/head_stages.h"
#include "headloc/head/silhouette.h"

namespace headloc {
namespace {

constexpr float kInfF = std::numeric_limits<float>::infinity();
constexpr float kNaNF = std::numeric_limits<float>::quiet_NaN();

bool same_bits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}
bool same_bits(float a, float b) {
  return std::bit_cast<std::uint32_t>(a) == std::bit_cast<std::uint32_t>(b);
}

// Values in (lo, hi]: continuous, or on a coarse grid (many ties), or all one value; ranks at
// the ends, repeated and in any order; small counts take the reference path, as do bounds it
// cannot bucket by (lo < 0, hi infinite).
TEST(HeadFastPaths, SelectPositiveRanksMatchesNthElement) {
  cv::RNG rng(5);
  std::vector<std::uint32_t> scratch;
  for (int trial = 0; trial < 300; ++trial) {
    const int n = trial < 20 ? 1 + trial : rng.uniform(1, 6000);
    const float lo = static_cast<float>(rng.uniform(0.0, 80.0));
    const float hi = lo + static_cast<float>(rng.uniform(1e-3, 60.0));
    const int kind = trial % 3;
    std::vector<float> v(static_cast<size_t>(n));
    for (float& x : v) {
      float y = static_cast<float>(rng.uniform(static_cast<double>(lo), static_cast<double>(hi)));
      if (kind == 1) y = lo + (hi - lo) * static_cast<float>(rng.uniform(1, 9)) / 8.0f;
      if (kind == 2) y = hi;
      x = std::clamp(std::max(y, std::nextafter(lo, kInfF)), lo, hi);
    }
    const size_t count = static_cast<size_t>(rng.uniform(1, 9));
    std::vector<size_t> ranks(count);
    for (size_t& r : ranks) {
      const double u = rng.uniform(0.0, 1.0);
      r = u < 0.1   ? 0
          : u < 0.2 ? static_cast<size_t>(n - 1)
                    : static_cast<size_t>(rng.uniform(0, n));
    }
    if (count > 1) ranks[1] = ranks[0];  // a repeated rank
    std::vector<float> expected(count), got(count, -1.0f);
    select_positive_ranks_reference(v.data(), v.size(), ranks.data(), count, expected.data());
    const std::vector<float> before = v;
    const bool bad_bounds = trial % 10 == 9;
    select_positive_ranks(v.data(), v.size(), bad_bounds ? -1.0f : lo, bad_bounds ? kInfF : hi,
                          ranks.data(), count, got.data(), scratch);
    for (size_t i = 0; i < count; ++i) {
      EXPECT_TRUE(same_bits(got[i], expected[i]))
          << "trial " << trial << " n " << n << " rank " << ranks[i] << ": " << got[i] << " vs "
          << expected[i];
    }
    EXPECT_EQ(v, before) << "trial " << trial;  // the input is not reordered
  }
}

TEST(HeadFastPaths, SmallKthSmallestMatchesNthElement) {
  cv::RNG rng(6);
  for (int trial = 0; trial < 2000; ++trial) {
    const int n = 1 + trial % 40;  // the vector path to 32, the plain loop above
    std::vector<float> v(static_cast<size_t>(n));
    for (float& x : v) {
      const double u = rng.uniform(0.0, 1.0);
      x = u < 0.3    ? static_cast<float>(rng.uniform(-3, 4)) * 0.25f  // ties
          : u < 0.35 ? (u < 0.325 ? kInfF : -kInfF)
                     : static_cast<float>(rng.uniform(-2.0, 2.0));
    }
    for (int k = 0; k < n; ++k) {
      ASSERT_TRUE(same_bits(small_kth_smallest(v.data(), n, k),
                            small_kth_smallest_reference(v.data(), n, k)))
          << "trial " << trial << " n " << n << " k " << k;
    }
  }
}

TEST(HeadFastPaths, NextUpMatchesNextafter) {
  constexpr double kMax = std::numeric_limits<double>::max();
  constexpr double kDenorm = std::numeric_limits<double>::denorm_min();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::vector<double> values = {0.0,
                                -0.0,
                                kDenorm,
                                -kDenorm,
                                kMax,
                                -kMax,
                                kInf,
                                -kInf,
                                1.0,
                                -1.0,
                                0.5,
                                -2.0,
                                1e-310,
                                -1e-310,
                                std::numeric_limits<double>::min(),
                                -std::numeric_limits<double>::min()};
  cv::RNG rng(7);
  for (int i = 0; i < 20000; ++i) {
    const std::uint64_t bits = (static_cast<std::uint64_t>(rng.next()) << 32) | rng.next();
    values.push_back(std::bit_cast<double>(bits));
    values.push_back(rng.uniform(-50.0, 50.0));
  }
  for (double x : values) {
    if (std::isnan(x)) {
      EXPECT_TRUE(std::isnan(next_up(x)));
      continue;
    }
    EXPECT_TRUE(same_bits(next_up(x), std::nextafter(x, kInf))) << x;
  }
}

// Every window inside the image, on random slice masks, for the silhouettes of several sizes.
TEST(HeadFastPaths, InsideCorrelationMatchesClamped) {
  cv::RNG rng(8);
  HeadLocatorOptions o;
  for (int trial = 0; trial < 20; ++trial) {
    cv::Mat slice(60, 70, CV_8UC1);
    rng.fill(slice, cv::RNG::UNIFORM, 0, 2);
    if (trial % 2) cv::GaussianBlur(slice * 255, slice, {5, 5}, 2), slice = slice > 128;
    cv::Mat mask = slice != 0, integral;
    cv::integral(mask, integral, CV_32S);
    const int w = 3 + trial, h = 4 + (trial * 5) / 4;
    const std::vector<ModelRect> model = silhouette_rects(w, h, o);
    const InsideModel inside = InsideModel::of(model, w, h, integral);
    for (int y = 0; y + h <= slice.rows; y += 3) {
      for (int x = 0; x + w <= slice.cols; x += 2) {
        int n = 0;
        const double s_i = box_sum(integral, x, y, x + w, y + h, &n) / 255.0;
        const double expected = model_correlation(integral, 255.0, model, x, y, s_i, n);
        const double got = model_correlation_inside(integral, 255.0, inside, x, y, s_i);
        ASSERT_TRUE(same_bits(got, expected)) << "trial " << trial << " at " << x << "," << y;
      }
    }
  }
}

// Pixels whose matches fall inside the crop, off its sides and rows, and far away (a diverged
// theta), on odd counts (the vector loop's tails); the AVX2 kernel where the processor has it.
TEST(HeadFastPaths, SurfaceResidualsMatchReference) {
  cv::RNG rng(9);
  for (int trial = 0; trial < 60; ++trial) {
    const cv::Size crop(20 + rng.uniform(0, 60), 10 + rng.uniform(0, 30));
    cv::Mat grey(crop, CV_32FC1), dx(crop, CV_32FC1);
    rng.fill(grey, cv::RNG::UNIFORM, 0.0, 255.0);
    rng.fill(dx, cv::RNG::UNIFORM, -40.0, 40.0);
    const cv::Point origin(rng.uniform(0, 200), rng.uniform(0, 100));
    const int n = rng.uniform(0, 300);
    std::vector<cv::Point> px(static_cast<size_t>(n));
    std::vector<cv::Vec4d> phi(static_cast<size_t>(n));
    std::vector<double> left(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) {
      px[static_cast<size_t>(i)] = {origin.x + rng.uniform(-5, crop.width + 20),
                                    origin.y + rng.uniform(-2, crop.height + 2)};
      const double du = rng.uniform(-1.0, 1.0), dv = rng.uniform(-1.0, 1.0);
      phi[static_cast<size_t>(i)] = {1.0, du, dv, du * du + dv * dv};
      left[static_cast<size_t>(i)] = rng.uniform(0.0, 255.0);
    }
    double theta[6] = {rng.uniform(0.0, 15.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0),
                       rng.uniform(-2.0, 2.0), rng.uniform(0.8, 1.2),  rng.uniform(-5.0, 5.0)};
    if (trial % 10 == 7) theta[0] = 1e12;  // every match far outside
    if (trial % 10 == 8) theta[1] = std::numeric_limits<double>::quiet_NaN();
    SurfaceResidualInput in;
    in.px = px.data();
    in.phi = phi.data();
    in.left_value = left.data();
    in.n = n;
    in.right_grey = &grey;
    in.right_dx = &dx;
    in.origin = origin;
    in.theta = theta;
    const size_t m = static_cast<size_t>(std::max(n, 1));
    std::vector<double> r0(m), v0(m), g0(m), r1(m), v1(m), g1(m);
    std::vector<int> i0(m), i1(m);
    const int expected =
        surface_residuals_reference(in, {r0.data(), v0.data(), g0.data(), i0.data()});
    const auto check = [&](int got, const char* which) {
      ASSERT_EQ(got, expected) << which << " trial " << trial;
      for (int j = 0; j < got; ++j) {
        const size_t k = static_cast<size_t>(j);
        ASSERT_EQ(i1[k], i0[k]) << which << " trial " << trial << " entry " << j;
        ASSERT_TRUE(same_bits(r1[k], r0[k]) && same_bits(v1[k], v0[k]) && same_bits(g1[k], g0[k]))
            << which << " trial " << trial << " entry " << j;
      }
    };
    check(surface_residuals(in, {r1.data(), v1.data(), g1.data(), i1.data()}), "dispatched");
#if defined(__x86_64__)
    if (detail::surface_residuals_use_avx2()) {
      check(detail::surface_residuals_avx2(in, {r1.data(), v1.data(), g1.data(), i1.data()}),
            "avx2");
    }
#endif
  }
}

// Disparity fields: head-like caps on a background, holes (NaN, +inf, 0, negative), noise;
// boxes inside, at every border and partly outside the image; with and without border_centre and
// the front window; every field of measure_centre and measure_relief compared.
TEST(HeadFastPaths, MeasureCentreAndReliefMatchReference) {
  const Rig rig = make_rectified_rig({320, 240}, 300, {159.5, 119.5}, 0.12);
  const LocatorCamera cam = LocatorCamera::of(rig);
  cv::RNG rng(10);
  int measured = 0;
  for (int trial = 0; trial < 120; ++trial) {
    HeadLocatorOptions o;
    o.border_centre = trial % 2 == 1;
    o.centre_front_window_m = trial % 3 == 0 ? 0.0 : 0.15;
    o.relief_edge_margin_px = trial % 4;
    o.unreliable_left_px = trial % 5 == 0 ? 30 : 0;
    const double z = rng.uniform(0.8, 4.0);
    const double rx = cam.f * 0.16 / z, ry = cam.f * 0.22 / z;
    const cv::Point2d c(rng.uniform(-rx, 320 + rx), rng.uniform(-ry, 240 + ry));
    cv::Mat d(240, 320, CV_32FC1);
    for (int v = 0; v < d.rows; ++v) {
      for (int u = 0; u < d.cols; ++u) {
        const double du = (u - c.x) / rx, dv = (v - c.y) / ry, rho2 = du * du + dv * dv;
        const double zz = rho2 < 1 ? z + 0.1 * rho2 : z + rng.uniform(0.3, 2.0);
        float val = static_cast<float>(cam.fb / zz + rng.uniform(-0.2, 0.2));
        const double hole = rng.uniform(0.0, 1.0);
        if (hole < 0.04) val = kNaNF;
        if (hole >= 0.04 && hole < 0.08) val = kInfF;
        if (hole >= 0.08 && hole < 0.10) val = 0.0f;
        if (hole >= 0.10 && hole < 0.11) val = -3.0f;
        d.at<float>(v, u) = val;
      }
    }
    const MeasureInput in{d, cam, o, cv::Vec4d(0, -1, 0, 1.9)};
    const float d_lo = static_cast<float>(cam.fb / (z + 0.25)),
                d_hi = static_cast<float>(cam.fb / (z - 0.15));
    const cv::Rect box(
        static_cast<int>(std::lround(c.x - rx)), static_cast<int>(std::lround(c.y - ry)),
        static_cast<int>(std::lround(2 * rx)), static_cast<int>(std::lround(2 * ry)));
    const std::optional<HeadMeasurements> a = measure_centre_reference(in, box, d_lo, d_hi);
    const std::optional<HeadMeasurements> b = measure_centre(in, box, d_lo, d_hi);
    ASSERT_EQ(a.has_value(), b.has_value()) << "trial " << trial;
    if (!a) continue;
    ++measured;
    EXPECT_TRUE(same_bits(a->centre.x, b->centre.x) && same_bits(a->centre.y, b->centre.y))
        << "trial " << trial;
    EXPECT_EQ(a->count, b->count) << "trial " << trial;
    EXPECT_TRUE(same_bits(a->z_surface, b->z_surface)) << "trial " << trial;
    EXPECT_TRUE(same_bits(a->spread_m, b->spread_m)) << "trial " << trial;
    EXPECT_TRUE(same_bits(a->visible_share, b->visible_share)) << "trial " << trial;
    EXPECT_TRUE(same_bits(a->centre_offset_share, b->centre_offset_share)) << "trial " << trial;
    HeadMeasurements ra = *a, rb = *a;
    const cv::Rect head =
        cv::Rect(static_cast<int>(std::lround(a->centre.x - a->rx)),
                 static_cast<int>(std::lround(a->centre.y - a->ry)), box.width, box.height) &
        cv::Rect(0, 0, d.cols, d.rows);
    measure_relief_reference(in, head, ra);
    measure_relief(in, head, rb);
    EXPECT_EQ(ra.relief_fitted, rb.relief_fitted) << "trial " << trial;
    EXPECT_EQ(ra.fit_pixels, rb.fit_pixels) << "trial " << trial;
    for (int k = 0; k < 4; ++k) EXPECT_TRUE(same_bits(ra.coef[k], rb.coef[k])) << "trial " << trial;
    EXPECT_TRUE(same_bits(ra.relief_m, rb.relief_m)) << "trial " << trial;
    EXPECT_TRUE(same_bits(ra.relief_t, rb.relief_t)) << "trial " << trial;
  }
  EXPECT_GT(measured, 40);  // most trials measure a head (the comparison is not vacuous)
}

}  // namespace
}  // namespace headloc
