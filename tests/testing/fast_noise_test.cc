// The soak's fast sensor noise (fast_noise.h) against the renderer's model (add_sensor_noise:
// Gaussian of sigma grey levels, rounded and saturated to 8 bits, drawn with cv::RNG): Philox's
// published answers, the float path against its double-precision reference, the draws' moments
// and tails, the rounded noise's histogram against the renderer's and the model's, fresh draws
// for every seed and stream, buffer reuse, bad input.
#include "headloc/testing/fast_noise.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

constexpr std::size_t kBlockDraws = 256;  // fast_noise.h: a block is 4 x 64 draws

double normal_cdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

// Random123's known-answer vectors for Philox4x32-10 (kat_vectors).
TEST(FastNoise, PhiloxGivesThePublishedAnswers) {
  using W = std::array<std::uint32_t, 4>;
  EXPECT_EQ(philox4x32_10({0, 0, 0, 0}, {0, 0}),
            (W{0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8}));
  EXPECT_EQ(
      philox4x32_10({0xffffffff, 0xffffffff, 0xffffffff, 0xffffffff}, {0xffffffff, 0xffffffff}),
      (W{0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd}));
  EXPECT_EQ(
      philox4x32_10({0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344}, {0xa4093822, 0x299f31d0}),
      (W{0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1}));
}

TEST(FastNoise, TheFloatPathIsTheDoublePrecisionReference) {
  std::vector<float> z(kBlockDraws * 3);
  double worst = 0;
  for (std::uint64_t seed : {1ull, 100003ull * 4 + 977, 0x0123456789abcdefull}) {
    for (std::uint32_t stream : {0u, 1u}) {
      for (std::uint32_t first : {0u, 3599u, 1000000u}) {
        fast_normals(seed, stream, first, 3, z.data());
        for (std::size_t k = 0; k < z.size(); ++k) {
          const double ref =
              fast_normal_reference(seed, stream, std::uint64_t{first} * kBlockDraws + k);
          worst = std::max(worst, std::abs(static_cast<double>(z[k]) - ref));
          ASSERT_NEAR(z[k], ref, kFastNormalTolerance) << seed << " " << stream << " " << k;
        }
      }
    }
  }
  EXPECT_GT(worst, 0.0);  // float against double: not the same arithmetic, the same numbers
}

// 2^22 draws: mean, variance, skewness, kurtosis within 6 standard errors, tails as the Gaussian's.
TEST(FastNoise, TheDrawsHaveTheGaussiansMomentsAndTails) {
  constexpr std::size_t kBlocks = 16384, kDraws = kBlocks * kBlockDraws;
  std::vector<float> z(kDraws);
  fast_normals(7 * 100003 + 12, 1, 0, kBlocks, z.data());
  double s1 = 0, s2 = 0, s3 = 0, s4 = 0, max_abs = 0;
  std::size_t beyond3 = 0, beyond4 = 0, below_minus1 = 0;
  for (float v : z) {
    const auto x = static_cast<double>(v);
    s1 += x;
    s2 += x * x;
    s3 += x * x * x;
    s4 += x * x * x * x;
    beyond3 += std::abs(x) > 3;
    beyond4 += std::abs(x) > 4;
    below_minus1 += x < -1;
    max_abs = std::max(max_abs, std::abs(x));
  }
  const auto n = static_cast<double>(kDraws);
  const double mean = s1 / n, var = s2 / n - mean * mean;
  EXPECT_NEAR(mean, 0.0, 6 * std::sqrt(1 / n));
  EXPECT_NEAR(var, 1.0, 6 * std::sqrt(2 / n));
  EXPECT_NEAR(s3 / n / std::pow(var, 1.5), 0.0, 6 * std::sqrt(6 / n));
  EXPECT_NEAR(s4 / n / (var * var), 3.0, 6 * std::sqrt(24 / n));
  const auto expect_share = [&](std::size_t count, double p, const char* what) {
    EXPECT_NEAR(static_cast<double>(count), n * p, 6 * std::sqrt(n * p)) << what;
  };
  expect_share(beyond3, 2 * normal_cdf(-3), "|z| > 3");
  expect_share(beyond4, 2 * normal_cdf(-4), "|z| > 4");
  expect_share(below_minus1, normal_cdf(-1), "z < -1");
  EXPECT_LE(max_abs, 5.78);  // U1's 2^23 levels: |z| <= sqrt(2 ln 2^24) (the header)
}

// Pearson's chi-square of level counts against the model's probabilities (bins of < 20 expected
// lumped into their neighbour towards the middle).
double chi_square(const std::vector<double>& counts, const std::vector<double>& p, double n) {
  double chi = 0, obs = 0, exp = 0;
  for (std::size_t i = 0; i < counts.size(); ++i) {
    obs += counts[i];
    exp += n * p[i];
    if (exp >= 20) {
      chi += (obs - exp) * (obs - exp) / exp;
      obs = exp = 0;
    }
  }
  if (exp > 0) chi += (obs - exp) * (obs - exp) / exp;
  return chi;
}

std::vector<double> level_counts(const cv::Mat& image) {
  std::vector<double> c(256, 0.0);
  for (int v = 0; v < image.rows; ++v) {
    const auto* p = image.ptr<std::uint8_t>(v);
    for (int k = 0; k < 3 * image.cols; ++k) c[p[k]] += 1;
  }
  return c;
}

// P(level) of the model: round(x + sigma z) saturated to 0..255.
std::vector<double> model_levels(double x, double sigma) {
  std::vector<double> p(256);
  for (int n = 0; n < 256; ++n) {
    const double hi = n == 255 ? 1.0 : normal_cdf((n + 0.5 - x) / sigma);
    const double lo = n == 0 ? 0.0 : normal_cdf((n - 0.5 - x) / sigma);
    p[static_cast<std::size_t>(n)] = hi - lo;
  }
  return p;
}

// A flat 640x480 ideal view at grey level x (the renderer's float, the soak's x64 fixed point)
// with the noise of each generator: both level histograms fit the model's (chi-square of ~15
// degrees of freedom below 60, p < 1e-6), a sigma 10% off does not, and the saturation at 0 and
// 255 is the model's.
TEST(FastNoise, TheRoundedNoiseIsTheRenderersModel) {
  const cv::Size size{640, 480};
  constexpr double kSigma = 1.5, kChiLimit = 60;
  for (double x : {100.25, 37.5, 0.75, 254.5}) {
    const cv::Mat ideal_f(size, CV_32FC3, cv::Scalar::all(x));
    const cv::Mat ideal16(size, CV_16UC3, cv::Scalar::all(x * 64));
    cv::Mat renderer_l, renderer_r, fast;
    add_sensor_noise(ideal_f, ideal_f, kSigma, 4 * 100003 + 30, renderer_l, renderer_r);
    add_fast_sensor_noise(ideal16, 64.0, kSigma, 4 * 100003 + 30, 0, fast);
    const double n = 3.0 * size.area();
    const double chi_renderer = chi_square(level_counts(renderer_l), model_levels(x, kSigma), n);
    const double chi_fast = chi_square(level_counts(fast), model_levels(x, kSigma), n);
    EXPECT_LT(chi_renderer, kChiLimit) << x;  // the check itself passes the renderer's noise
    EXPECT_LT(chi_fast, kChiLimit) << x;
    EXPECT_GT(chi_square(level_counts(fast), model_levels(x, 1.1 * kSigma), n), 4 * kChiLimit) << x;
    EXPECT_GT(chi_square(level_counts(fast), model_levels(x + 0.1, kSigma), n), 4 * kChiLimit) << x;
    // Mean and standard deviation of the levels: the renderer's within sampling error.
    cv::Scalar m_r, s_r, m_f, s_f;
    cv::meanStdDev(renderer_l.reshape(1), m_r, s_r);
    cv::meanStdDev(fast.reshape(1), m_f, s_f);
    EXPECT_NEAR(m_f[0], m_r[0], 6 * 1.6 * std::sqrt(2 / n)) << x;
    EXPECT_NEAR(s_f[0], s_r[0], 0.01) << x;
  }
}

TEST(FastNoise, EverySeedAndStreamIsAFreshDraw) {
  constexpr std::size_t kBlocks = 64, kDraws = kBlocks * kBlockDraws;
  const std::uint64_t base = 4 * 100003;
  std::vector<std::vector<float>> draws;
  for (std::uint64_t frame : {30, 31, 60, 1000000}) {
    for (std::uint32_t stream : {0u, 1u}) {
      draws.emplace_back(kDraws);
      fast_normals(base + frame, stream, 0, kBlocks, draws.back().data());
    }
  }
  std::vector<float> later(kDraws);  // the same stream's later blocks are new draws too
  fast_normals(base + 30, 0, kBlocks, kBlocks, later.data());
  draws.push_back(later);
  for (std::size_t a = 0; a < draws.size(); ++a) {
    for (std::size_t b = a + 1; b < draws.size(); ++b) {
      double sab = 0, saa = 0, sbb = 0;
      std::size_t equal = 0;
      for (std::size_t k = 0; k < kDraws; ++k) {
        const auto x = static_cast<double>(draws[a][k]), y = static_cast<double>(draws[b][k]);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
        equal += draws[a][k] == draws[b][k];
      }
      EXPECT_LT(std::abs(sab / std::sqrt(saa * sbb)), 6 / std::sqrt(static_cast<double>(kDraws)))
          << a << " " << b;
      EXPECT_LT(equal, 3u) << a << " " << b;
    }
  }
}

TEST(FastNoise, TheImagePathIsTheReferenceAndReusesItsBuffer) {
  cv::Mat ideal16(48, 64, CV_16UC3);
  cv::RNG(3).fill(ideal16, cv::RNG::UNIFORM, 0, 256 * 64);
  cv::Mat fast, ref;
  add_fast_sensor_noise(ideal16, 64.0, 1.5, 99, 1, fast);
  add_fast_sensor_noise_reference(ideal16, 64.0, 1.5, 99, 1, ref);
  ASSERT_EQ(fast.type(), CV_8UC3);
  ASSERT_EQ(fast.size(), ideal16.size());
  // The same draws: a byte differs only where float and double round a value at .5 apart.
  EXPECT_LE(cv::norm(fast, ref, cv::NORM_INF), 1.0);
  EXPECT_LE(cv::countNonZero(fast.reshape(1) != ref.reshape(1)), 2);
  const std::uint8_t* data = fast.data;
  add_fast_sensor_noise(ideal16, 64.0, 1.5, 100, 1, fast);
  EXPECT_EQ(fast.data, data);                           // reused, not reallocated
  EXPECT_GT(cv::norm(fast, ref, cv::NORM_L1), 1000.0);  // another seed: another draw
  // An element count that is not a whole number of blocks (the last block's first draws).
  cv::Mat odd16 = ideal16(cv::Rect(0, 0, 37, 5)).clone(), odd_fast, odd_ref;
  add_fast_sensor_noise(odd16, 64.0, 1.5, 99, 0, odd_fast);
  add_fast_sensor_noise_reference(odd16, 64.0, 1.5, 99, 0, odd_ref);
  EXPECT_LE(cv::norm(odd_fast, odd_ref, cv::NORM_INF), 1.0);
  EXPECT_LE(cv::countNonZero(odd_fast.reshape(1) != odd_ref.reshape(1)), 1);
  // sigma 0: the ideal rounded.
  add_fast_sensor_noise(ideal16, 64.0, 0.0, 99, 0, fast);
  cv::Mat rounded;
  ideal16.convertTo(rounded, CV_8UC3, 1.0 / 64);
  EXPECT_EQ(cv::norm(fast, rounded, cv::NORM_INF), 0.0);
}

TEST(FastNoise, BadInputIsRefused) {
  cv::Mat out;
  EXPECT_THROW(add_fast_sensor_noise(cv::Mat(4, 4, CV_8UC3), 64, 1.5, 1, 0, out), OptionError);
  EXPECT_THROW(add_fast_sensor_noise(cv::Mat(), 64, 1.5, 1, 0, out), OptionError);
  const cv::Mat ok(4, 4, CV_16UC3, cv::Scalar::all(0));
  EXPECT_THROW(add_fast_sensor_noise(ok, 0, 1.5, 1, 0, out), OptionError);
  EXPECT_THROW(add_fast_sensor_noise(ok, 64, -1, 1, 0, out), OptionError);
  EXPECT_THROW(add_fast_sensor_noise(ok, 64, std::nan(""), 1, 0, out), OptionError);
  EXPECT_THROW(add_fast_sensor_noise_reference(ok, 64, 51, 1, 0, out), OptionError);
}

}  // namespace
}  // namespace headloc
