// A fast generator of the renderer's sensor noise model, for the soak's later loops
// (sequence_loop.h). The renderer's model (add_sensor_noise) is: every channel of every pixel of an
// ideal view gets independent Gaussian noise of mean 0 and standard deviation sigma grey levels,
// and the sum is rounded to the nearest 8-bit level and saturated to 0..255. The renderer draws it
// with cv::RNG (one sequential stream per frame); that stays as it is, every documented figure
// depends on it. This is the same model from another generator:
//
//   - Uniform bits: Philox4x32-10 (Salmon, Moraes, Dror, Shaw, "Parallel random numbers: as easy as
//     1, 2, 3", SC 2011), a counter-based generator: the four words of counter (j, stream, 0, 0)
//     under key (seed mod 2^32, seed / 2^32) are a pure function of them, so any draw of any frame
//     is computed on its own and the loop vectorises (no sequential state).
//   - Normal draws: Box-Muller. Words (a, b) of a counter give
//       U1 = (floor(a / 2^9) + 0.5) / 2^23              in (0, 1), 2^23 levels
//       q  = floor(b / 2^30), F = (floor(b mod 2^30 / 2^7) + 0.5) / 2^23 in (0, 1)
//       phi = (F - 0.5) pi / 2, theta = q pi / 2 + phi   uniform over the circle
//       z0 = r cos(theta), z1 = r sin(theta), r = sqrt(-2 ln U1),
//     words (c, d) the next pair: draws 4j .. 4j+3 of (seed, stream). The float path uses Cephes'
//     polynomials for ln on [sqrt(1/2), sqrt(2)) and sin / cos on [-pi/4, pi/4]; within
//     kFastNormalTolerance of the double-precision reference from the same bits
//     (fast_normal_reference). U1's 2^23 levels put |z| <= sqrt(2 ln 2^24) = 5.77: the Gaussian
//     beyond 5.77 sigma (probability 8e-9, 0.015 draws of a 640x480 pair) is not drawn.
//   - Rounding: the noisy value clamped to 0..255 and rounded to nearest (ties to even, as
//     cv::saturate_cast), so the output is an 8-bit BGR view.
// Tests (tests/testing/fast_noise_test.cc) compare the float path with the reference, and the
// rounded noise's moments and histogram with the renderer's (add_sensor_noise).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include <opencv2/core.hpp>

namespace headloc {

// |fast_normals - fast_normal_reference| at most this (float polynomials against double libm).
constexpr double kFastNormalTolerance = 2e-5;

// Philox4x32-10 of the counter under the key.
std::array<std::uint32_t, 4> philox4x32_10(std::array<std::uint32_t, 4> counter,
                                           std::array<std::uint32_t, 2> key);

// out[k] = draw first_block x 4 + k of (seed, stream), k = 0 .. 4 x blocks - 1 (the float path).
void fast_normals(std::uint64_t seed, std::uint32_t stream, std::uint32_t first_block,
                  std::size_t blocks, float* out);

// Draw i of (seed, stream) from the same bits, in double precision with std::log, std::cos, ...
double fast_normal_reference(std::uint64_t seed, std::uint32_t stream, std::uint64_t i);

// dst = the ideal view with the noise, rounded to 8 bits: for element i (in memory order, channel
// fastest) saturate(round(ideal[i] / scale + sigma x draw i of (seed, stream))). ideal: CV_16UC3,
// grey level x scale (sequence_loop.h keeps the ideal views so); dst becomes CV_8UC3 of its size
// and is reused when it already is (no allocation per frame). sigma 0..50, scale > 0.
void add_fast_sensor_noise(const cv::Mat& ideal16, double scale, double sigma, std::uint64_t seed,
                           std::uint32_t stream, cv::Mat& dst);

// The same from fast_normal_reference, one element at a time (tests).
void add_fast_sensor_noise_reference(const cv::Mat& ideal16, double scale, double sigma,
                                     std::uint64_t seed, std::uint32_t stream, cv::Mat& dst);

}  // namespace headloc
