// The optimised verification loops (head_kernels.h) against their plain references: the same bits.
#include "headloc/head/head_kernels.h"

#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

namespace headloc {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

bool same_bits(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int y = 0; y < a.rows; ++y)
    if (std::memcmp(a.ptr(y), b.ptr(y), a.cols * a.elemSize()) != 0) return false;
  return true;
}

bool same_bits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

// Random disparities with the values the engine hands over (0, NaN, +-inf, negative, ordinary)
// and a validity mask of 0, 1 and 255, on odd widths (the vector loop's tails), a view into a
// larger image (row padding), an output that shares the disparity's buffer and one of another
// size; an empty mask copies.
TEST(HeadKernels, MeasuredDisparityMatchesCloneAndSetTo) {
  cv::RNG rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    const int w = 1 + rng.uniform(0, 90), h = 1 + rng.uniform(0, 20);
    cv::Mat big(h + 2, w + 5, CV_32FC1);
    rng.fill(big, cv::RNG::UNIFORM, -5.0, 70.0);
    cv::Mat d = trial % 2 ? big(cv::Rect(3, 1, w, h)) : big(cv::Rect(0, 0, w, h)).clone();
    cv::Mat valid(h, w, CV_8UC1);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const double u = rng.uniform(0.0, 1.0);
        float& v = d.at<float>(y, x);
        if (u < 0.05) v = 0.0f;
        if (u >= 0.05 && u < 0.08) v = kNaN;
        if (u >= 0.08 && u < 0.11) v = kInf;
        if (u >= 0.11 && u < 0.13) v = -kInf;
        const double k = rng.uniform(0.0, 1.0);
        valid.at<std::uint8_t>(y, x) = k < 0.3 ? 0 : k < 0.6 ? 1 : 255;
      }
    cv::Mat expected, got;
    measured_disparity_reference(d, valid, expected);
    if (trial % 3 == 0) got = d;  // shares the input: must not be written into
    if (trial % 3 == 1) got.create(3, 3, CV_8UC1);
    const cv::Mat d_before = d.clone();
    measured_disparity(d, valid, got);
    EXPECT_TRUE(same_bits(got, expected)) << "trial " << trial << " " << w << "x" << h;
    EXPECT_TRUE(same_bits(d, d_before)) << "trial " << trial;
    cv::Mat copy_expected, copy_got;
    measured_disparity_reference(d, cv::Mat(), copy_expected);
    measured_disparity(d, cv::Mat(), copy_got);
    EXPECT_TRUE(same_bits(copy_got, copy_expected)) << "trial " << trial;
  }
}

// Rows of disparities around a head 2.2-2.8 m away (so that many points fall in the level band
// and many outside it), with invalid values, columns left of u_first and beyond the image,
// negative starts, steps 2..6 and both parities of the point count; a null row counts none.
TEST(HeadKernels, LevelPointsMatchReference) {
  cv::RNG rng(5);
  LevelRowTest t;
  t.f = 520, t.cx = 318.5, t.cy = 241.25, t.fb = 520 * 0.12;
  t.cols = 640;
  long long level_total = 0, points_total = 0;
  std::vector<float> row(640);
  for (int trial = 0; trial < 400; ++trial) {
    const double z = rng.uniform(2.2, 2.8);
    t.c3 = cv::Vec3d(rng.uniform(-0.8, 0.8), rng.uniform(-0.5, 0.3), z);
    const cv::Vec3d up(rng.uniform(-0.1, 0.1), -1.0, rng.uniform(-0.3, 0.3));
    t.up = up / cv::norm(up);
    t.u_first = trial % 4 == 0 ? 0 : 64;
    // Rows near the head's own (where the level band lies) and anywhere.
    const int v = trial % 2 ? static_cast<int>(t.cy + t.c3[1] * t.f / z) + rng.uniform(-25, 25)
                            : rng.uniform(0, 480);
    for (float& d : row) {
      const double u = rng.uniform(0.0, 1.0);
      d = u < 0.06   ? 0.0f
          : u < 0.09 ? kNaN
          : u < 0.15 ? kInf
          : u < 0.17 ? -3.0f
                     : static_cast<float>(t.fb / (z + rng.uniform(-0.35, 0.35)));
    }
    const double u_centre = t.cx + t.c3[0] * t.f / z;
    const int half = rng.uniform(60, 200);
    const int u0 = static_cast<int>(u_centre) - half, u1 = static_cast<int>(u_centre) + half;
    const int step = rng.uniform(2, 7);
    const long long expected = count_level_points_reference(row.data(), v, u0, u1, step, t);
    EXPECT_EQ(count_level_points(row.data(), v, u0, u1, step, t), expected)
        << "trial " << trial << " u " << u0 << ".." << u1 << " step " << step;
    EXPECT_EQ(detail::count_level_points_sse2(row.data(), v, u0, u1, step, t), expected)
        << "trial " << trial;
#if defined(__x86_64__)
    if (detail::level_points_use_avx()) {
      EXPECT_EQ(detail::count_level_points_avx(row.data(), v, u0, u1, step, t), expected)
          << "trial " << trial;
    }
#endif
    EXPECT_EQ(count_level_points(row.data(), v, u0, u0 + step, step, t),
              count_level_points_reference(row.data(), v, u0, u0 + step, step, t));
    EXPECT_EQ(count_level_points(nullptr, v, u0, u1, step, t), 0);
    level_total += expected;
    points_total += (u1 - u0) / step + 1;
  }
  // The rows exercise both outcomes.
  EXPECT_GT(level_total, points_total / 50);
  EXPECT_LT(level_total, points_total / 2);
}

// Residuals below, at and above the Huber threshold (and 0), basis functions of a real fit's
// range, an index that skips pixels; entries below the diagonal are left as they were.
TEST(HeadKernels, HuberNormalSumsMatchReference) {
  cv::RNG rng(3);
  for (int trial = 0; trial < 30; ++trial) {
    const int pixels = 1 + rng.uniform(0, 700);
    std::vector<cv::Vec4d> phi(static_cast<size_t>(pixels));
    for (cv::Vec4d& f : phi) {
      const double du = rng.uniform(-1.0, 1.0), dv = rng.uniform(-1.0, 1.0);
      f = cv::Vec4d(1.0, du, dv, du * du + dv * dv);
    }
    const double c = rng.uniform(2.0, 12.0);
    std::vector<int> index;
    std::vector<double> r, value, dx;
    for (int i = 0; i < pixels; ++i) {
      if (rng.uniform(0.0, 1.0) < 0.1) continue;
      index.push_back(i);
      const double u = rng.uniform(0.0, 1.0);
      r.push_back(u < 0.05 ? 0.0 : u < 0.1 ? c : u < 0.15 ? -c : rng.uniform(-4 * c, 4 * c));
      value.push_back(rng.uniform(0.0, 255.0));
      dx.push_back(rng.uniform(-40.0, 40.0));
    }
    const double gain = rng.uniform(0.7, 1.3);
    HuberNormalSums expected, got;
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < a; ++b) expected.h[a][b] = got.h[a][b] = 100.0 * a + b;
    huber_normal_sums_reference(phi.data(), index.data(), r.data(), value.data(), dx.data(),
                                r.size(), gain, c, expected);
    huber_normal_sums(phi.data(), index.data(), r.data(), value.data(), dx.data(), r.size(), gain,
                      c, got);
    for (int a = 0; a < 6; ++a) {
      EXPECT_TRUE(same_bits(got.g[a], expected.g[a])) << "trial " << trial << " g" << a;
      for (int b = 0; b < 6; ++b)
        EXPECT_TRUE(same_bits(got.h[a][b], expected.h[a][b]))
            << "trial " << trial << " h" << a << b << ": " << got.h[a][b] << " vs "
            << expected.h[a][b];
    }
    EXPECT_TRUE(same_bits(got.wsum, expected.wsum)) << "trial " << trial;
    EXPECT_TRUE(same_bits(got.wss, expected.wss)) << "trial " << trial;
    EXPECT_GT(expected.h[3][3], 0.0);
  }
}

}  // namespace
}  // namespace headloc
