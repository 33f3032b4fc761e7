#include "headloc/stereo/interest.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "simd_clones.h"
#include "stage_kernels.h"

namespace headloc {

void InterestOptions::validate() const {
  require_option(k == 1 || k == 3 || k == 9 || k == 27, "interest_k", std::to_string(k),
                 "a power of 3: 1, 3, 9 or 27");
  require_option(window >= 1 && window % 2 == 1, "interest window", std::to_string(window),
                 "an odd size >= 1");
}

cv::Mat interest_response(const cv::Mat& gray, const InterestOptions& o) {
  o.validate();
  CV_Assert(gray.type() == CV_8UC1);
  const int w = gray.cols, h = gray.rows, k = o.k;
  cv::Mat block;  // S: k x k block sums, as float (exact for k <= 27: 729 * 255 < 2^24)
  if (k == 1) {
    gray.convertTo(block, CV_32F);
  } else {
    cv::boxFilter(gray, block, CV_32F, cv::Size(k, k), cv::Point(-1, -1), false,
                  cv::BORDER_REPLICATE);
  }
  // Per-pixel |I * W_j| for the four directions, where all taps lie inside the image.
  const int dx[4][2] = {{-k, k}, {0, 0}, {k, -k}, {k, -k}};
  const int dy[4][2] = {{-k, k}, {-k, k}, {-k, k}, {0, 0}};
  cv::Mat response(h, w, CV_32FC1, cv::Scalar(0));
  cv::Mat min_mean;
  const float inv_area = 1.0f / static_cast<float>(k * k);
  for (int j = 0; j < 4; ++j) {
    response.setTo(0);
    const int x0 = std::max({0, -dx[j][0], -dx[j][1]}),
              x1 = std::min({w, w - dx[j][0], w - dx[j][1]});
    const int y0 = std::max({0, -dy[j][0], -dy[j][1]}),
              y1 = std::min({h, h - dy[j][0], h - dy[j][1]});
    for (int y = y0; y < y1; ++y) {
      const float* a = block.ptr<float>(y + dy[j][0]) + dx[j][0];
      const float* b = block.ptr<float>(y + dy[j][1]) + dx[j][1];
      float* out = response.ptr<float>(y);
      for (int x = x0; x < x1; ++x) out[x] = std::abs(a[x] - b[x]) * inv_area;
    }
    cv::Mat mean;
    cv::boxFilter(response, mean, CV_32F, cv::Size(o.window, o.window), cv::Point(-1, -1), true,
                  cv::BORDER_REPLICATE);
    // Where a direction's taps leave the image there is no evidence against the pixel.
    if (y0 > 0) mean.rowRange(0, y0).setTo(1e9);
    if (y1 < h) mean.rowRange(y1, h).setTo(1e9);
    if (x0 > 0) mean.colRange(0, x0).setTo(1e9);
    if (x1 < w) mean.colRange(x1, w).setTo(1e9);
    if (j == 0) {
      min_mean = mean;
    } else {
      cv::min(min_mean, mean, min_mean);
    }
  }
  return min_mean;
}

void interest_mask(const cv::Mat& gray, const InterestOptions& o, cv::Mat& mask) {
  if (o.threshold <= 0) {
    mask.create(gray.size(), CV_8UC1);
    mask.setTo(255);
    return;
  }
  const cv::Mat response = interest_response(gray, o);
  cv::compare(response, static_cast<double>(o.threshold), mask, cv::CMP_GT);
}

namespace {

HEADLOC_AVX2_CLONES void absdiff_row(const uint8_t* __restrict a, const uint8_t* __restrict c,
                                     int x0, int x1, uint8_t* __restrict p) {
  for (int x = x0; x < x1; ++x) {
    const uint8_t u = a[x], v = c[x];
    p[x] = static_cast<uint8_t>(std::max(u, v) - std::min(u, v));
  }
}

// c[x] += in[x] - out[x]: the running column sum moved down one row (16-bit modular arithmetic,
// exact since a column sum is at most 15 * 255).
HEADLOC_AVX2_CLONES void slide(uint16_t* __restrict c, const uint8_t* __restrict in,
                               const uint8_t* __restrict out, int w) {
  for (int x = 0; x < w; ++x) c[x] = static_cast<uint16_t>(c[x] + in[x] - out[x]);
}

}  // namespace

InterestOperator::InterestOperator(const InterestOptions& options)
    : options_(options), kernels_(&detail::select_stage_kernels()) {
  options_.validate();
}

// k = 1 in one pass over the rows: for each direction the row of |I * W_j| (0 where a tap leaves
// the image) is kept in a ring of the last B + 1 rows and summed along y as a running column sum
// (add the entering row, subtract the leaving one), held with B / 2 border-replicated columns on
// each side; the row kernel then sums each along x and takes the minimum over the directions
// (stage_kernels.h). The window sums are those of absdiff + boxFilter(BORDER_REPLICATE): the
// replicated box filter is separable in either order, and every sum is exact (at most 225 * 255).
void InterestOperator::compute_k1(const cv::Mat& gray, cv::Mat& mask) {
  const int w = gray.cols, h = gray.rows, b = options_.window, r = b / 2;
  // Taps of W1..W4 for k = 1, as (dx0, dy0, dx1, dy1).
  constexpr int kTaps[4][4] = {{-1, -1, 1, 1}, {0, -1, 0, 1}, {1, -1, -1, 1}, {1, 0, -1, 0}};
  const int ring = b + 1;
  diff_ring_.create(4 * ring, w, CV_8UC1);
  colsum_.create(4, w + 2 * r, CV_16UC1);
  colsum_.setTo(0);
  const double limit = static_cast<double>(options_.threshold) * b * b;
  const int keep_above = limit >= 65535 ? 65535 : static_cast<int>(std::floor(limit));
  const auto clamp_row = [&](int y) { return std::clamp(y, 0, h - 1); };
  const auto ring_row = [&](int j, int y) { return diff_ring_.ptr<uint8_t>(j * ring + y % ring); };
  // Row y of the differences of direction j: the two taps' rows, and the columns [x0, x1) where
  // both lie inside the image (none where a row leaves it).
  struct Taps {
    const uint8_t* a;
    const uint8_t* c;
    int x0, x1;
  };
  const auto taps = [&](int j, int y) {
    const int* t = kTaps[j];
    const bool row_inside = y + std::min(t[1], t[3]) >= 0 && y + std::max(t[1], t[3]) < h;
    if (!row_inside) return Taps{nullptr, nullptr, 0, 0};
    return Taps{gray.ptr<uint8_t>(y + t[1]) + t[0], gray.ptr<uint8_t>(y + t[3]) + t[2],
                std::max(0, -std::min(t[0], t[2])), std::min(w, w - std::max(t[0], t[2]))};
  };
  const auto difference = [&](int j, int y) {
    const Taps t = taps(j, y);
    uint8_t* p = ring_row(j, y);
    std::fill(p, p + w, uint8_t{0});
    if (t.x1 > t.x0) absdiff_row(t.a, t.c, t.x0, t.x1, p);
  };
  // Prime with the window of row -1, rows -r-1 .. r-1 (clamped): row 0 then adds row r and
  // subtracts row -r-1.
  const uint16_t* sums[4];
  for (int j = 0; j < 4; ++j) {
    for (int y = 0; y <= std::min(r, h - 1); ++y) difference(j, y);
    uint16_t* c = colsum_.ptr<uint16_t>(j) + r;
    sums[j] = c;
    for (int dy = -r - 1; dy < r; ++dy) {
      const uint8_t* row = ring_row(j, clamp_row(dy));
      for (int x = 0; x < w; ++x) c[x] = static_cast<uint16_t>(c[x] + row[x]);
    }
  }
  mask.create(gray.size(), CV_8UC1);
  for (int y = 0; y < h; ++y) {
    const int enter = clamp_row(y + r), leave = clamp_row(y - r - 1);
    for (int j = 0; j < 4; ++j) {
      uint16_t* c = colsum_.ptr<uint16_t>(j) + r;
      if (y + r < h && y + r > r) {  // a row not yet in the ring: computed and added at once
        const Taps t = taps(j, enter);
        kernels_->difference_slide(t.a, t.c, t.x0, t.x1, w, ring_row(j, leave), ring_row(j, enter),
                                   c);
      } else {
        slide(c, ring_row(j, enter), ring_row(j, leave), w);
      }
      std::fill(c - r, c, c[0]);
      std::fill(c + w, c + w + r, c[w - 1]);
    }
    kernels_->interest_row(sums, w, r, y == 0 || y == h - 1, keep_above, mask.ptr<uint8_t>(y));
  }
}

// |I * W_j| of eq. 7 is a difference of two block sums; summed over the B x B window in int32 it is
// exact, and "mean > t" becomes "sum > t B^2 k^2". Border handling as in interest_response: a
// direction whose taps leave the image does not count (its sum is set to the maximum), and the
// window sum replicates the border.
void InterestOperator::compute(const cv::Mat& gray, cv::Mat& mask) {
  CV_Assert(gray.type() == CV_8UC1);
  const InterestOptions& o = options_;
  if (gray.empty()) {  // nothing to measure (the row kernels need a pixel)
    mask.create(gray.size(), CV_8UC1);
    return;
  }
  if (o.threshold <= 0) {
    mask.create(gray.size(), CV_8UC1);
    mask.setTo(255);
    return;
  }
  if (o.k == 1 && o.window <= 15) return compute_k1(gray, mask);
  const int w = gray.cols, h = gray.rows, k = o.k;
  // k = 1 (the default): the differences are 8-bit and a window sum of them fits 16 bits for
  // B <= 15, so every step runs on OpenCV's 8/16-bit vector code. Larger k: 32-bit.
  const bool small = k == 1 && o.window <= 15;
  const int work_type = small ? CV_16U : CV_32S;
  if (k == 1) {
    block_ = gray;
  } else {
    cv::boxFilter(gray, block_, CV_32S, cv::Size(k, k), cv::Point(-1, -1), false,
                  cv::BORDER_REPLICATE);
  }
  const int dx[4][2] = {{-k, k}, {0, 0}, {k, -k}, {k, -k}};
  const int dy[4][2] = {{-k, k}, {-k, k}, {-k, k}, {0, 0}};
  diff_.create(h, w, small ? CV_8UC1 : CV_32SC1);
  const double no_evidence = small ? 65535.0 : static_cast<double>(std::numeric_limits<int>::max());
  for (int j = 0; j < 4; ++j) {
    diff_.setTo(0);
    const int x0 = std::max({0, -dx[j][0], -dx[j][1]}),
              x1 = std::min({w, w - dx[j][0], w - dx[j][1]});
    const int y0 = std::max({0, -dy[j][0], -dy[j][1]}),
              y1 = std::min({h, h - dy[j][0], h - dy[j][1]});
    if (x1 > x0 && y1 > y0) {
      const cv::Rect inside(x0, y0, x1 - x0, y1 - y0);
      cv::Mat dst = diff_(inside);
      cv::absdiff(block_(inside + cv::Point(dx[j][0], dy[j][0])),
                  block_(inside + cv::Point(dx[j][1], dy[j][1])), dst);
    }
    cv::boxFilter(diff_, sum_, work_type, cv::Size(o.window, o.window), cv::Point(-1, -1), false,
                  cv::BORDER_REPLICATE);
    if (y0 > 0) sum_.rowRange(0, y0).setTo(no_evidence);
    if (y1 < h) sum_.rowRange(y1, h).setTo(no_evidence);
    if (x0 > 0) sum_.colRange(0, x0).setTo(no_evidence);
    if (x1 < w) sum_.colRange(x1, w).setTo(no_evidence);
    if (j == 0) {
      sum_.copyTo(min_sum_);
    } else {
      cv::min(min_sum_, sum_, min_sum_);
    }
  }
  // sum / (B^2 k^2) > t  <=>  sum > t B^2 k^2.
  const double limit = static_cast<double>(o.threshold) * o.window * o.window * k * k;
  cv::compare(min_sum_, limit, mask, cv::CMP_GT);
}

}  // namespace headloc
