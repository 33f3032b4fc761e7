// The pose estimator's fast kernels (pose_kernels.h) against their references, to the bit: the
// grey window against cv::getRectSubPix + cv::cvtColor, the area resize against cv::resize
// INTER_AREA, the basis row against its eight partial sums written out as before, the basis dot
// products against the column-by-column sums. (The shipped model end to end, fast against
// reference kernels on rendered views: tests/pose/pose_test.cc.)
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/pose/pose_kernels.h"

namespace headloc {
namespace {

// A textured BGR (or grey) image: random pixels over a smooth ramp, so that every bilinear
// weight and every area tap meets varied values, saturated ones included.
cv::Mat test_image(cv::Size size, int channels, unsigned seed) {
  cv::Mat img(size, CV_8UC(channels));
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> noise(-60, 60);
  for (int v = 0; v < size.height; ++v) {
    auto* row = img.ptr<std::uint8_t>(v);
    for (int u = 0; u < size.width * channels; ++u) {
      const int ramp = (u * 7 + v * 3) % 256;
      row[u] = cv::saturate_cast<std::uint8_t>(ramp + noise(rng) * ((u + v) % 3));
    }
  }
  return img;
}

int differing_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return -1;
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  return cv::countNonZero(diff.reshape(1));
}

TEST(PoseKernels, GreyWindowMatchesGetRectSubPixAndCvtColorToTheBit) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> pos(-20.f, 370.f), posv(-20.f, 270.f);
  std::uniform_int_distribution<int> side(8, 180);
  for (const int channels : {3, 1}) {
    const cv::Mat left = test_image({352, 256}, channels, 11U + static_cast<unsigned>(channels));
    int inside = 0;
    for (int t = 0; t < 400; ++t) {
      const cv::Size size(side(rng), side(rng));
      // Every fourth centre at a whole or half pixel: weights 0 and 2^16 exactly.
      cv::Point2f c(pos(rng), posv(rng));
      if (t % 4 == 0) c = {std::round(c.x * 2) / 2, std::round(c.y * 2) / 2};
      cv::Mat fast, ref;
      pose_grey_window(left, size, c, fast);
      pose_grey_window_reference(left, size, c, ref);
      ASSERT_EQ(differing_pixels(fast, ref), 0)
          << channels << " channels, " << size << " at " << c << " (try " << t << ")";
      const cv::Point2f corner(c.x - static_cast<float>(size.width - 1) * 0.5f,
                               c.y - static_cast<float>(size.height - 1) * 0.5f);
      if (corner.x >= 0 && corner.y >= 0 && corner.x + static_cast<float>(size.width) < 351.f &&
          corner.y + static_cast<float>(size.height) < 255.f) {
        ++inside;
      }
    }
    EXPECT_GT(inside, 50) << "too few windows inside the image test the fast path";
  }
}

// The grey conversion over every blue and green value with 16 reds (1M colours), taken by a
// window at a whole pixel (the bilinear weights 2^16, 0, 0, 0: the pixels themselves).
TEST(PoseKernels, GreyWindowConvertsEveryColourAsCvtColor) {
  cv::Mat left(1026, 1026, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int r = 0; r < 16; ++r) {
    for (int g = 0; g < 256; ++g) {
      for (int b = 0; b < 256; ++b) {
        const int i = (r * 256 + g) * 256 + b;
        left.at<cv::Vec3b>(i / 1024, i % 1024) =
            cv::Vec3b(static_cast<std::uint8_t>(b), static_cast<std::uint8_t>(g),
                      static_cast<std::uint8_t>(r * 17));
      }
    }
  }
  cv::Mat fast, ref;
  // Centre of a 1024 x 1024 window with its corner at (0, 0): 511.5.
  pose_grey_window(left, {1024, 1024}, {511.5f, 511.5f}, fast);
  pose_grey_window_reference(left, {1024, 1024}, {511.5f, 511.5f}, ref);
  EXPECT_EQ(differing_pixels(fast, ref), 0);
}

TEST(PoseKernels, AreaResizeMatchesCvResizeToTheBit) {
  int general = 0;
  for (int side = 17; side <= 260; ++side) {
    for (const int out : {32, 16, 64}) {
      if (side < out) continue;
      for (const int aspect : {0, 3}) {
        const cv::Mat src =
            test_image({side, side + aspect}, 1, static_cast<unsigned>(side * 7 + out + aspect));
        cv::Mat fast, ref;
        pose_resize_area(src, {out, out}, fast);
        pose_resize_area_reference(src, {out, out}, ref);
        ASSERT_EQ(differing_pixels(fast, ref), 0) << src.size() << " to " << out;
        if (side % out != 0) ++general;
      }
    }
  }
  EXPECT_GT(general, 500);
  // A flat white image stays white (the weights of a cell sum to about 1; rounding to 255).
  const cv::Mat white(125, 125, CV_8U, cv::Scalar(255));
  cv::Mat small;
  pose_resize_area(white, {32, 32}, small);
  EXPECT_EQ(cv::countNonZero(small != 255), 0);
}

// The eight partial sums of the basis row as they were written before the AVX2 clone (the
// baseline compile of this file: no clone, no fused multiply-add).
void rbf_row_eight_sums(const float* x, const cv::Mat& centres, double gamma, double* out) {
  constexpr int kLanes = 8;
  const int k = centres.cols, whole = k - k % kLanes;
  for (int j = 0; j < centres.rows; ++j) {
    const float* c = centres.ptr<float>(j);
    float acc[kLanes] = {};
    for (int i = 0; i < whole; i += kLanes) {
      for (int l = 0; l < kLanes; ++l) {
        const float d = x[i + l] - c[i + l];
        acc[l] += d * d;
      }
    }
    float d2 = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (int i = whole; i < k; ++i) d2 += (x[i] - c[i]) * (x[i] - c[i]);
    out[j] = std::exp(-gamma * static_cast<double>(d2));
  }
}

TEST(PoseKernels, BasisRowMatchesItsEightPartialSumsToTheBit) {
  std::mt19937 rng(9);
  std::normal_distribution<float> g(0.f, 1.f);
  for (const int k : {64, 13, 3}) {
    cv::Mat centres(300, k, CV_32F), x(1, k, CV_32F);
    for (int j = 0; j < centres.rows; ++j) {
      for (int i = 0; i < k; ++i) centres.at<float>(j, i) = g(rng);
    }
    for (int i = 0; i < k; ++i) x.at<float>(i) = g(rng);
    std::vector<double> fast(300), lanes(300), ref(300);
    pose_rbf_row(x.ptr<float>(0), centres, 1.0 / k, fast.data());
    rbf_row_eight_sums(x.ptr<float>(0), centres, 1.0 / k, lanes.data());
    pose_rbf_row_reference(x.ptr<float>(0), centres, 1.0 / k, ref.data());
    for (size_t j = 0; j < fast.size(); ++j) {
      ASSERT_EQ(std::bit_cast<std::uint64_t>(fast[j]), std::bit_cast<std::uint64_t>(lanes[j]))
          << k << " " << j << ": " << fast[j] << " against " << lanes[j];
      EXPECT_NEAR(fast[j], ref[j], 1e-6 * std::max(ref[j], 1e-3));
    }
  }
}

TEST(PoseKernels, BasisDotsMatchTheColumnByColumnSumsToTheBit) {
  std::mt19937 rng(4);
  std::normal_distribution<double> g(0.0, 1.0);
  for (const int cols : {7, 3, 8, 9}) {
    cv::Mat w(2001, cols, CV_64F);
    std::vector<double> phi(2001);
    for (int j = 0; j < w.rows; ++j) {
      phi[static_cast<size_t>(j)] = std::exp(-std::abs(g(rng)));
      for (int c = 0; c < cols; ++c) w.at<double>(j, c) = 1e3 * g(rng);  // cancelling weights
    }
    const cv::Mat padded = pose_pad_basis_weights(w);
    ASSERT_EQ(padded.cols % 8, 0);
    std::vector<double> fast(static_cast<size_t>(padded.cols)), ref(static_cast<size_t>(cols));
    pose_basis_dots(phi.data(), padded, fast.data());
    pose_basis_dots_reference(phi.data(), w, ref.data());
    for (int c = 0; c < cols; ++c) {
      EXPECT_EQ(std::bit_cast<std::uint64_t>(fast[static_cast<size_t>(c)]),
                std::bit_cast<std::uint64_t>(ref[static_cast<size_t>(c)]))
          << cols << " columns, column " << c;
    }
    for (int c = cols; c < padded.cols; ++c) EXPECT_EQ(fast[static_cast<size_t>(c)], 0.0);
  }
}

TEST(PoseKernels, ProjectionMatchesCvGemmToTheBit) {
  std::mt19937 rng(8);
  std::normal_distribution<float> g(0.f, 1.f);
  for (const int n : {324, 13, 1}) {
    for (const int k : {64, 5, 8}) {
      cv::Mat ev(k, n, CV_32F), xs(1, n, CV_32F);
      for (int i = 0; i < k; ++i) {
        for (int j = 0; j < n; ++j) ev.at<float>(i, j) = g(rng) / std::sqrt(static_cast<float>(n));
      }
      const cv::Mat evt = pose_transpose_eigenvectors(ev);
      for (int t = 0; t < 20; ++t) {
        for (int j = 0; j < n; ++j) xs.at<float>(j) = 3.f * g(rng);
        cv::Mat ref, back_ref;
        pose_project_row_reference(xs, ev, ref);
        std::vector<float> fast(static_cast<size_t>(k)), back(static_cast<size_t>(n));
        pose_project_row(xs.ptr<float>(0), evt, k, fast.data());
        ASSERT_EQ(std::memcmp(fast.data(), ref.ptr<float>(0), sizeof(float) * fast.size()), 0)
            << n << " x " << k;
        pose_back_project_row_reference(ref, ev, back_ref);
        pose_back_project_row(ref.ptr<float>(0), ev, back.data());
        ASSERT_EQ(std::memcmp(back.data(), back_ref.ptr<float>(0), sizeof(float) * back.size()), 0)
            << n << " x " << k;
      }
    }
  }
}

}  // namespace
}  // namespace headloc
