#include "headloc/testing/fast_noise.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <string>

#include "headloc/core/error.h"

// The float path is one plain loop compiled three times, for AVX-512 (x86-64-v4: Philox's 32 x 32
// -> 64-bit products 8 at a time, 2.8x the AVX2 clone's speed here), AVX2 and the baseline x86-64,
// the loader picking the clone this processor runs (as lib/stereo's simd_clones.h; not under TSan,
// whose runtime is not up when an ifunc resolver runs). No clone contracts a x b + c into a fused
// multiply-add (-ffp-contract=off, lib/testing/CMakeLists.txt), so all give the same floats.
#if defined(__SANITIZE_THREAD__)
#define HEADLOC_NOISE_NO_IFUNC 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define HEADLOC_NOISE_NO_IFUNC 1
#endif
#endif
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(HEADLOC_NOISE_NO_IFUNC)
#define HEADLOC_NOISE_CLONES __attribute__((target_clones("arch=x86-64-v4", "avx2", "default")))
#else
#define HEADLOC_NOISE_CLONES
#endif

namespace headloc {

namespace {

constexpr std::uint32_t kPhiloxM0 = 0xD2511F53u, kPhiloxM1 = 0xCD9E8D57u;
constexpr std::uint32_t kPhiloxW0 = 0x9E3779B9u, kPhiloxW1 = 0xBB67AE85u;
constexpr int kPhiloxRounds = 10;
constexpr int kBlockCounters = 64;  // counters of a block: its 4 x 64 draws, word pair by pair
constexpr std::size_t kBlockDraws = 4 * kBlockCounters;

// The uniforms of a word pair (a, b), as the header states them.
float u1_of(std::uint32_t a) {
  return (static_cast<float>(static_cast<std::int32_t>(a >> 9)) + 0.5f) * 0x1p-23f;
}
int quadrant_of(std::uint32_t b) { return static_cast<int>(b >> 30); }
float f_of(std::uint32_t b) {
  return (static_cast<float>(static_cast<std::int32_t>((b & 0x3FFFFFFFu) >> 7)) + 0.5f) * 0x1p-23f;
}

// Cephes logf for x in (0, 1] (normal floats): x = m 2^e, m in [sqrt(1/2), sqrt(2)).
inline float log_poly(float x) {
  const auto bits = std::bit_cast<std::uint32_t>(x);
  float e = static_cast<float>(static_cast<std::int32_t>(bits >> 23) - 126);
  float m = std::bit_cast<float>((bits & 0x007FFFFFu) | 0x3F000000u);  // [0.5, 1)
  const bool low = m < 0.707106781186547524f;
  e = low ? e - 1.0f : e;
  m = low ? m + m - 1.0f : m - 1.0f;
  const float z = m * m;
  float y = 7.0376836292e-2f;
  y = y * m - 1.1514610310e-1f;
  y = y * m + 1.1676998740e-1f;
  y = y * m - 1.2420140846e-1f;
  y = y * m + 1.4249322787e-1f;
  y = y * m - 1.6668057665e-1f;
  y = y * m + 2.0000714765e-1f;
  y = y * m - 2.4999993993e-1f;
  y = y * m + 3.3333331174e-1f;
  y = y * m * z;
  y = y + -2.12194440e-4f * e;
  y = y + -0.5f * z;
  return m + y + 0.693359375f * e;
}

// Cephes sinf and cosf on [-pi/4, pi/4].
inline float sin_poly(float x) {
  const float z = x * x;
  return ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * x + x;
}
inline float cos_poly(float x) {
  const float z = x * x;
  return ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z -
         0.5f * z + 1.0f;
}

// One block's 256 draws (counters 64 x block .. 64 x block + 63) into out: out[64 w + t], w = 0 z0
// of (a, b), 1 z1 of (a, b), 2 z0 of (c, d), 3 z1 of (c, d) of counter t.
HEADLOC_NOISE_CLONES
void normals_block(std::uint32_t key0, std::uint32_t key1, std::uint32_t stream,
                   std::uint32_t block, float* out) {
  std::uint32_t c0[kBlockCounters], c1[kBlockCounters], c2[kBlockCounters], c3[kBlockCounters];
  const std::uint32_t first = block * kBlockCounters;
  for (int t = 0; t < kBlockCounters; ++t) {
    c0[t] = first + static_cast<std::uint32_t>(t);
    c1[t] = stream;
    c2[t] = 0;
    c3[t] = 0;
  }
  std::uint32_t k0 = key0, k1 = key1;
  for (int round = 0; round < kPhiloxRounds; ++round) {
    for (int t = 0; t < kBlockCounters; ++t) {
      const std::uint64_t p0 = static_cast<std::uint64_t>(kPhiloxM0) * c0[t];
      const std::uint64_t p1 = static_cast<std::uint64_t>(kPhiloxM1) * c2[t];
      const auto hi0 = static_cast<std::uint32_t>(p0 >> 32), lo0 = static_cast<std::uint32_t>(p0);
      const auto hi1 = static_cast<std::uint32_t>(p1 >> 32), lo1 = static_cast<std::uint32_t>(p1);
      const std::uint32_t n0 = hi1 ^ c1[t] ^ k0, n2 = hi0 ^ c3[t] ^ k1;
      c0[t] = n0;
      c1[t] = lo1;
      c2[t] = n2;
      c3[t] = lo0;
    }
    k0 += kPhiloxW0;
    k1 += kPhiloxW1;
  }
  for (int pair = 0; pair < 2; ++pair) {
    const std::uint32_t* wa = pair == 0 ? c0 : c2;
    const std::uint32_t* wb = pair == 0 ? c1 : c3;
    float* cos_out = out + (2 * pair) * kBlockCounters;
    float* sin_out = out + (2 * pair + 1) * kBlockCounters;
    for (int t = 0; t < kBlockCounters; ++t) {
      const float r = std::sqrt(-2.0f * log_poly(u1_of(wa[t])));
      const float phi = (f_of(wb[t]) - 0.5f) * 1.57079632679489662f;
      const float c = cos_poly(phi), s = sin_poly(phi);
      const int q = quadrant_of(wb[t]);
      // (cos, sin) of q pi/2 + phi: (c, s), (-s, c), (-c, -s), (s, -c).
      const bool odd = (q & 1) != 0;
      const float sign = (q & 2) != 0 ? -1.0f : 1.0f;
      const float cq = odd ? -s : c, sq = odd ? c : s;
      cos_out[t] = r * (sign * cq);
      sin_out[t] = r * (sign * sq);
    }
  }
}

// dst[k] = saturate(round(ideal[k] x inv_scale + sigma x z[k])), k < n.
HEADLOC_NOISE_CLONES
void quantise(const std::uint16_t* ideal, const float* z, std::size_t n, float inv_scale,
              float sigma, std::uint8_t* dst) {
  constexpr float kRound = 12582912.0f;  // 1.5 x 2^23: x + kRound - kRound rounds to nearest even
  for (std::size_t k = 0; k < n; ++k) {
    float v = static_cast<float>(ideal[k]) * inv_scale + sigma * z[k];
    v = std::min(std::max(v, 0.0f), 255.0f);
    v = (v + kRound) - kRound;
    dst[k] = static_cast<std::uint8_t>(static_cast<std::int32_t>(v));
  }
}

void require_noise_input(const cv::Mat& ideal16, double scale, double sigma) {
  require_option(ideal16.type() == CV_16UC3 && !ideal16.empty(), "add_fast_sensor_noise ideal",
                 std::to_string(ideal16.type()), "a non-empty CV_16UC3 view");
  require_option(std::isfinite(scale) && scale > 0, "add_fast_sensor_noise scale",
                 std::to_string(scale), "> 0");
  require_option(std::isfinite(sigma) && sigma >= 0 && sigma <= 50, "add_fast_sensor_noise sigma",
                 std::to_string(sigma), "0..50 grey levels");
  require_option(ideal16.total() * 3 / kBlockDraws < 0xFFFFFFFFull / kBlockCounters,
                 "add_fast_sensor_noise ideal", std::to_string(ideal16.total()) + " pixels",
                 "fewer than 2^32 counters");
}

void make_output(const cv::Mat& ideal16, cv::Mat& dst) {
  if (dst.size() != ideal16.size() || dst.type() != CV_8UC3 || !dst.isContinuous()) {
    dst = cv::Mat(ideal16.size(), CV_8UC3);
  }
}

}  // namespace

std::array<std::uint32_t, 4> philox4x32_10(std::array<std::uint32_t, 4> c,
                                           std::array<std::uint32_t, 2> key) {
  for (int round = 0; round < kPhiloxRounds; ++round) {
    const std::uint64_t p0 = static_cast<std::uint64_t>(kPhiloxM0) * c[0];
    const std::uint64_t p1 = static_cast<std::uint64_t>(kPhiloxM1) * c[2];
    c = {static_cast<std::uint32_t>(p1 >> 32) ^ c[1] ^ key[0], static_cast<std::uint32_t>(p1),
         static_cast<std::uint32_t>(p0 >> 32) ^ c[3] ^ key[1], static_cast<std::uint32_t>(p0)};
    key[0] += kPhiloxW0;
    key[1] += kPhiloxW1;
  }
  return c;
}

void fast_normals(std::uint64_t seed, std::uint32_t stream, std::uint32_t first_block,
                  std::size_t blocks, float* out) {
  const auto key0 = static_cast<std::uint32_t>(seed), key1 = static_cast<std::uint32_t>(seed >> 32);
  for (std::size_t b = 0; b < blocks; ++b) {
    normals_block(key0, key1, stream, first_block + static_cast<std::uint32_t>(b),
                  out + b * kBlockDraws);
  }
}

double fast_normal_reference(std::uint64_t seed, std::uint32_t stream, std::uint64_t i) {
  const std::uint64_t block = i / kBlockDraws, k = i % kBlockDraws;
  const std::uint64_t w = k / kBlockCounters, t = k % kBlockCounters;
  const std::array<std::uint32_t, 4> x =
      philox4x32_10({static_cast<std::uint32_t>(block * kBlockCounters + t), stream, 0, 0},
                    {static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32)});
  const std::uint32_t a = w < 2 ? x[0] : x[2], b = w < 2 ? x[1] : x[3];
  const double u1 = (static_cast<double>(a >> 9) + 0.5) / 8388608.0;
  const double f = (static_cast<double>((b & 0x3FFFFFFFu) >> 7) + 0.5) / 8388608.0;
  const double theta = (b >> 30) * (M_PI / 2) + (f - 0.5) * (M_PI / 2);
  const double r = std::sqrt(-2.0 * std::log(u1));
  return w % 2 == 0 ? r * std::cos(theta) : r * std::sin(theta);
}

void add_fast_sensor_noise(const cv::Mat& ideal16, double scale, double sigma, std::uint64_t seed,
                           std::uint32_t stream, cv::Mat& dst) {
  require_noise_input(ideal16, scale, sigma);
  const cv::Mat ideal = ideal16.isContinuous() ? ideal16 : ideal16.clone();
  make_output(ideal, dst);
  const std::size_t n = ideal.total() * 3;
  const auto* in = ideal.ptr<std::uint16_t>();
  auto* out = dst.ptr<std::uint8_t>();
  const auto key0 = static_cast<std::uint32_t>(seed), key1 = static_cast<std::uint32_t>(seed >> 32);
  alignas(64) float z[kBlockDraws];
  const auto inv_scale = static_cast<float>(1.0 / scale);
  const auto sigma_f = static_cast<float>(sigma);
  for (std::size_t k = 0, block = 0; k < n; k += kBlockDraws, ++block) {
    normals_block(key0, key1, stream, static_cast<std::uint32_t>(block), z);
    quantise(in + k, z, std::min(kBlockDraws, n - k), inv_scale, sigma_f, out + k);
  }
}

void add_fast_sensor_noise_reference(const cv::Mat& ideal16, double scale, double sigma,
                                     std::uint64_t seed, std::uint32_t stream, cv::Mat& dst) {
  require_noise_input(ideal16, scale, sigma);
  dst.create(ideal16.size(), CV_8UC3);
  std::uint64_t i = 0;
  for (int v = 0; v < ideal16.rows; ++v) {
    const auto* in = ideal16.ptr<std::uint16_t>(v);
    auto* out = dst.ptr<std::uint8_t>(v);
    for (int k = 0; k < 3 * ideal16.cols; ++k, ++i) {
      out[k] = cv::saturate_cast<std::uint8_t>(in[k] / scale +
                                               sigma * fast_normal_reference(seed, stream, i));
    }
  }
}

}  // namespace headloc
