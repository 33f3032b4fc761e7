#include "headloc/stereo/interest.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "simd_clones.h"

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

// out[x] = sum_{k < b} q[x + k] (q holds w + b - 1 values). By doubling: run[x] holds the sum of
// `len` values from x, len = 1, 2, 4, ...; the set bits of b are added to out from the left. About
// 2 log2(b) passes instead of b. run: w + b values of scratch.
HEADLOC_AVX2_CLONES void box_row(const uint8_t* __restrict q, int w, int b,
                                 uint16_t* __restrict out, uint16_t* __restrict run) {
  const int n = w + b - 1;
  for (int x = 0; x < n; ++x) run[x] = q[x];
  for (int x = 0; x < w; ++x) out[x] = 0;
  int len = 1, offset = 0;  // out[x] sums q[x .. x + offset)
  while (true) {
    if (b & len) {
      for (int x = 0; x < w; ++x) out[x] = static_cast<uint16_t>(out[x] + run[x + offset]);
      offset += len;
    }
    if (2 * len > b) break;
    // run[x] = run[x] + run[x + len]: sums of 2 len values, valid for x + 2 len <= n.
    for (int x = 0; x + 2 * len <= n; ++x) run[x] = static_cast<uint16_t>(run[x] + run[x + len]);
    len *= 2;
  }
}

HEADLOC_AVX2_CLONES void absdiff_row(const uint8_t* __restrict a, const uint8_t* __restrict c,
                                     int x0, int x1, uint8_t* __restrict p) {
  for (int x = x0; x < x1; ++x) {
    const uint8_t u = a[x], v = c[x];
    p[x] = static_cast<uint8_t>(std::max(u, v) - std::min(u, v));
  }
}

HEADLOC_AVX2_CLONES void slide(uint16_t* __restrict c, const uint16_t* __restrict in,
                               const uint16_t* __restrict out, int w) {
  for (int x = 0; x < w; ++x) c[x] = static_cast<uint16_t>(c[x] + in[x] - out[x]);
}

}  // namespace

// Row y of the keep-mask from the four column sums. A direction whose taps leave the image does
// not count: W1..W3 need rows y - 1 and y + 1, W1, W3 and W4 columns x - 1 and x + 1.
HEADLOC_AVX2_CLONES void InterestOperator::min_row(int y, int keep_above,
                                                   uint8_t* __restrict m) const {
  const int w = colsum_.cols, h = rows_;
  const uint16_t* __restrict c0 = colsum_.ptr<uint16_t>(0);
  const uint16_t* __restrict c1 = colsum_.ptr<uint16_t>(1);
  const uint16_t* __restrict c2 = colsum_.ptr<uint16_t>(2);
  const uint16_t* __restrict c3 = colsum_.ptr<uint16_t>(3);
  const int keep = keep_above;
  if (y >= 1 && y < h - 1) {
    for (int x = 1; x < w - 1; ++x) {
      const uint16_t s = std::min(std::min(c0[x], c1[x]), std::min(c2[x], c3[x]));
      m[x] = static_cast<int>(s) > keep ? 255 : 0;
    }
    for (const int x : {0, w - 1}) m[x] = static_cast<int>(c1[x]) > keep ? 255 : 0;
  } else {
    for (int x = 1; x < w - 1; ++x) m[x] = static_cast<int>(c3[x]) > keep ? 255 : 0;
    for (const int x : {0, w - 1}) m[x] = 65535 > keep ? 255 : 0;
  }
}

InterestOperator::InterestOperator(const InterestOptions& options) : options_(options) {
  options_.validate();
}

// k = 1 in one pass over the rows: for each direction the row of |I * W_j| (0 where a tap leaves
// the image) is summed along x on a border-replicated copy, kept in a ring of the last B + 1 rows,
// and summed along y as a running column sum (add the entering row, subtract the leaving one; exact
// in 16-bit modular arithmetic since a window sum is at most 225 * 255). The same sums as the
// absdiff + boxFilter(BORDER_REPLICATE) formulation, without four full-image passes.
void InterestOperator::compute_k1(const cv::Mat& gray, cv::Mat& mask) {
  const int w = gray.cols, h = gray.rows, b = options_.window, r = b / 2;
  rows_ = h;
  // Taps of W1..W4 for k = 1, as (dx0, dy0, dx1, dy1).
  constexpr int kTaps[4][4] = {{-1, -1, 1, 1}, {0, -1, 0, 1}, {1, -1, -1, 1}, {1, 0, -1, 0}};
  const int ring = b + 1;
  hsum_.create(4 * ring, w, CV_16UC1);
  colsum_.create(4, w, CV_16UC1);
  colsum_.setTo(0);
  padded_.resize(static_cast<size_t>(w + 2 * r));
  run_.resize(static_cast<size_t>(w + b));
  const double limit = static_cast<double>(options_.threshold) * b * b;
  const int keep_above = limit >= 65535 ? 65535 : static_cast<int>(std::floor(limit));
  const auto clamp_row = [&](int y) { return std::clamp(y, 0, h - 1); };
  // Row y of the horizontal sums of direction j into the ring.
  const auto horizontal = [&](int j, int y) {
    const int* t = kTaps[j];
    const bool row_inside = y + std::min(t[1], t[3]) >= 0 && y + std::max(t[1], t[3]) < h;
    const int x0 = std::max(0, -std::min(t[0], t[2])), x1 = std::min(w, w - std::max(t[0], t[2]));
    uint8_t* p = padded_.data() + r;
    std::fill(p, p + w, uint8_t{0});
    if (row_inside)
      absdiff_row(gray.ptr<uint8_t>(y + t[1]) + t[0], gray.ptr<uint8_t>(y + t[3]) + t[2], x0, x1,
                  p);
    std::fill(padded_.data(), p, p[0]);
    std::fill(p + w, p + w + r, p[w - 1]);
    box_row(padded_.data(), w, b, hsum_.ptr<uint16_t>(j * ring + y % ring), run_.data());
  };
  // Prime with the window of row -1, rows -r-1 .. r-1 (clamped): row 0 then adds row r and
  // subtracts row -r-1.
  for (int j = 0; j < 4; ++j) {
    for (int y = 0; y <= std::min(r, h - 1); ++y) horizontal(j, y);
    uint16_t* c = colsum_.ptr<uint16_t>(j);
    for (int dy = -r - 1; dy < r; ++dy) {
      const uint16_t* row = hsum_.ptr<uint16_t>(j * ring + clamp_row(dy) % ring);
      for (int x = 0; x < w; ++x) c[x] = static_cast<uint16_t>(c[x] + row[x]);
    }
  }
  mask.create(gray.size(), CV_8UC1);
  for (int y = 0; y < h; ++y) {
    uint8_t* m = mask.ptr<uint8_t>(y);
    const int enter = clamp_row(y + r), leave = clamp_row(y - r - 1);
    for (int j = 0; j < 4; ++j) {
      if (y + r < h && y + r > r) horizontal(j, enter);
      uint16_t* c = colsum_.ptr<uint16_t>(j);
      const uint16_t* in = hsum_.ptr<uint16_t>(j * ring + enter % ring);
      const uint16_t* out = hsum_.ptr<uint16_t>(j * ring + leave % ring);
      slide(c, in, out, w);
    }
    min_row(y, keep_above, m);
  }
}

// |I * W_j| of eq. 7 is a difference of two block sums; summed over the B x B window in int32 it is
// exact, and "mean > t" becomes "sum > t B^2 k^2". Border handling as in interest_response: a
// direction whose taps leave the image does not count (its sum is set to the maximum), and the
// window sum replicates the border.
void InterestOperator::compute(const cv::Mat& gray, cv::Mat& mask) {
  CV_Assert(gray.type() == CV_8UC1);
  const InterestOptions& o = options_;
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
