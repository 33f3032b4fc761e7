#include <algorithm>
#include <cstring>

#include "channel_tables.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_model.h"

namespace headloc {
namespace {

constexpr int kMinLutBits = 5;
constexpr int kMaxLutBits = 8;
constexpr int kMaxDilation = 31;
// Gray-World: a channel whose mean is below this many grey levels is left unscaled.
constexpr double kMinChannelMean = 1.0;

void require_bgr(const cv::Mat& bgr) {
  if (bgr.empty() || bgr.type() != CV_8UC3)
    throw Error("skin classifier: expected a non-empty 8-bit BGR image, got " + describe(bgr));
}

// The rule with R > G and R > B already known: max = R, and |R - G| > 15 then implies
// max - min > 15 (tests check equality with skin_rule over all 2^24 colours).
inline uint8_t rule_fast(int b, int g, int r) {
  const bool s = (r > 95) & (g > 40) & (b > 20) & (r - g > 15) & (r > b);
  return static_cast<uint8_t>(-static_cast<int>(s));
}

}  // namespace

void SkinClassifierOptions::validate() const {
  require_option(dilation_size >= 3 && dilation_size <= kMaxDilation && dilation_size % 2 == 1,
                 "dilation_size", std::to_string(dilation_size), "an odd number 3..31");
  require_option(lut_bits >= kMinLutBits && lut_bits <= kMaxLutBits, "lut_bits",
                 std::to_string(lut_bits), "5..8");
  require_option(!override_threshold || std::isfinite(threshold), "threshold",
                 std::to_string(threshold), "a finite log-likelihood ratio");
}

ChannelGains gray_world_gains(const cv::Mat& bgr) {
  require_bgr(bgr);
  uint64_t sum[3] = {0, 0, 0};
  for (int y = 0; y < bgr.rows; ++y) {
    const uint8_t* p = bgr.ptr<uint8_t>(y);
    // 32-bit row sums (a row of up to 2^24 pixels cannot overflow) vectorise better.
    uint32_t sb = 0, sg = 0, sr = 0;
    for (int x = 0; x < bgr.cols; ++x) {
      sb += p[3 * x];
      sg += p[3 * x + 1];
      sr += p[3 * x + 2];
    }
    sum[0] += sb;
    sum[1] += sg;
    sum[2] += sr;
  }
  const double n = static_cast<double>(bgr.total());
  const double a[3] = {static_cast<double>(sum[0]) / n, static_cast<double>(sum[1]) / n,
                       static_cast<double>(sum[2]) / n};
  const double t = (a[0] + a[1] + a[2]) / 3;  // eq. 7: the achromatic target t_n
  ChannelGains g;
  for (size_t c = 0; c < 3; ++c)
    g.bgr[c] = a[c] < kMinChannelMean ? 1.0f : static_cast<float>(t / a[c]);
  return g;
}

SkinClassifier::SkinClassifier(const SkinModel& model, const SkinClassifierOptions& options)
    : options_(options) {
  options_.validate();
  if (options_.method == SkinMethod::kRule) {
    use_gray_world_ = options_.gray_world == GrayWorldMode::kEveryFrame;
    return;
  }
  model.validate();
  use_gray_world_ = options_.gray_world == GrayWorldMode::kEveryFrame ||
                    (options_.gray_world == GrayWorldMode::kFromModel && model.gray_world);
  const std::vector<float> scores = skin_lut_scores(model, options_.lut_bits);
  const double threshold = model.decision == SkinDecision::kNonEmptyBucket ? 0.0
                           : options_.override_threshold                   ? options_.threshold
                                                                           : model.threshold;
  lut_.resize(scores.size());
  for (size_t i = 0; i < scores.size(); ++i)
    lut_[i] = static_cast<double>(scores[i]) > threshold ? 255 : 0;
}

SkinClassifier SkinClassifier::rule_based(SkinClassifierOptions options) {
  options.method = SkinMethod::kRule;
  options.validate();
  SkinClassifier c;
  c.options_ = options;
  c.use_gray_world_ = options.gray_world == GrayWorldMode::kEveryFrame;
  return c;
}

void SkinClassifier::classify(const cv::Mat& bgr, cv::Mat& mask) const {
  require_bgr(bgr);
  classify(bgr, mask, use_gray_world_ ? gray_world_gains(bgr) : ChannelGains{});
}

namespace {

// Classifies one row of pixels (the per-pixel decision, no dilation).
struct RowClassifier {
  const uint8_t* lut = nullptr;  // null: the rule
  int k = 6;
  bool plain = true;
  skin_detail::ChannelTables tables;

  void operator()(const uint8_t* __restrict p, uint8_t* __restrict m, int cols) const {
    if (lut != nullptr) {
      const int shift = 8 - k;
      if (plain) {
        for (int x = 0; x < cols; ++x) {
          const uint32_t idx = (static_cast<uint32_t>(p[3 * x] >> shift) << (2 * k)) |
                               (static_cast<uint32_t>(p[3 * x + 1] >> shift) << k) |
                               static_cast<uint32_t>(p[3 * x + 2] >> shift);
          m[x] = lut[idx];
        }
      } else {
        const auto& t = tables.index;
        for (int x = 0; x < cols; ++x)
          m[x] = lut[t[0][p[3 * x]] | t[1][p[3 * x + 1]] | t[2][p[3 * x + 2]]];
      }
    } else if (plain) {
      for (int x = 0; x < cols; ++x) m[x] = rule_fast(p[3 * x], p[3 * x + 1], p[3 * x + 2]);
    } else {
      const auto& t = tables.value;
      for (int x = 0; x < cols; ++x)
        m[x] = rule_fast(t[0][p[3 * x]], t[1][p[3 * x + 1]], t[2][p[3 * x + 2]]);
    }
  }
};

// The row classifier for these options, model table and channel gains.
RowClassifier make_row_classifier(const SkinClassifierOptions& options,
                                  const std::vector<uint8_t>& lut, const ChannelGains& gains) {
  RowClassifier row;
  row.plain = skin_detail::unit_gains(gains);
  if (options.method == SkinMethod::kModel) {
    row.lut = lut.data();
    row.k = options.lut_bits;
  }
  if (!row.plain) skin_detail::make_channel_tables(gains, row.lut ? row.k : 8, row.tables);
  return row;
}

// The fused path (classification and dilation in one pass over the image) keeps the last `size`
// horizontally dilated rows in a stack buffer of this many bytes.
constexpr int kFusedMaxCols = 4096;
constexpr int kFusedRingBytes = 7 * kFusedMaxCols;

}  // namespace

void SkinClassifier::classify(const cv::Mat& bgr, cv::Mat& mask, const ChannelGains& gains) const {
  const int size = options_.dilation_size;
  if (!options_.dilate || bgr.cols > kFusedMaxCols || size * bgr.cols > kFusedRingBytes) {
    classify_pixels(bgr, mask, gains);
    if (options_.dilate) dilate_mask_in_place(mask, size);
    return;
  }
  require_bgr(bgr);
  mask.create(bgr.size(), CV_8UC1);
  const RowClassifier row = make_row_classifier(options_, lut_, gains);
  const int rows = bgr.rows, cols = bgr.cols, r = size / 2;
  uint8_t raw[kFusedMaxCols + 2 * kMaxDilation];  // one classified row with zero margins
  uint8_t ring[kFusedRingBytes];                  // horizontally dilated rows, slot yi % size
  std::memset(raw, 0, static_cast<size_t>(r));
  std::memset(raw + r + cols, 0, static_cast<size_t>(r));
  for (int yi = 0; yi < rows + r; ++yi) {
    if (yi < rows) {
      row(bgr.ptr<uint8_t>(yi), raw + r, cols);
      uint8_t* __restrict h = ring + (yi % size) * cols;
      const uint8_t* __restrict in = raw;
      for (int x = 0; x < cols; ++x) h[x] = in[x];
      for (int k = 1; k < size; ++k)
        for (int x = 0; x < cols; ++x) h[x] = std::max(h[x], in[x + k]);
    }
    const int yo = yi - r;
    if (yo < 0) continue;
    uint8_t* __restrict out = mask.ptr<uint8_t>(yo);
    const int y0 = std::max(0, yo - r), y1 = std::min(rows - 1, yo + r);
    const uint8_t* __restrict first = ring + (y0 % size) * cols;
    for (int x = 0; x < cols; ++x) out[x] = first[x];
    for (int yy = y0 + 1; yy <= y1; ++yy) {
      const uint8_t* __restrict in = ring + (yy % size) * cols;
      for (int x = 0; x < cols; ++x) out[x] = std::max(out[x], in[x]);
    }
  }
}

void SkinClassifier::classify_pixels(const cv::Mat& bgr, cv::Mat& mask,
                                     const ChannelGains& gains) const {
  require_bgr(bgr);
  mask.create(bgr.size(), CV_8UC1);
  const RowClassifier row = make_row_classifier(options_, lut_, gains);
  for (int y = 0; y < bgr.rows; ++y) row(bgr.ptr<uint8_t>(y), mask.ptr<uint8_t>(y), bgr.cols);
}

// Two passes, both in place. Horizontal: each row is processed in chunks copied to a stack
// buffer (with the window's margins), so the row can be overwritten with the running maximum.
// Vertical: the horizontal result of a row is kept in bit 0 while bit 7 receives the vertical
// maximum; a row is turned into 0/255 once no later row needs its bit 0.
void dilate_mask_in_place(cv::Mat& mask, int size) {
  require_option(size >= 3 && size <= kMaxDilation && size % 2 == 1, "dilation_size",
                 std::to_string(size), "an odd number 3..31");
  if (mask.empty()) return;
  if (mask.type() != CV_8UC1)
    throw Error("dilate_mask_in_place: expected a CV_8UC1 mask, got " + describe(mask));
  const int r = size / 2;
  const int rows = mask.rows, cols = mask.cols;
  constexpr int kChunk = 2048;
  uint8_t buf[kChunk + 2 * kMaxDilation];
  uint8_t carry[kMaxDilation];  // original values of the r pixels left of the current chunk
  for (int y = 0; y < rows; ++y) {
    uint8_t* m = mask.ptr<uint8_t>(y);
    int have_carry = 0;
    for (int x0 = 0; x0 < cols; x0 += kChunk) {
      const int n = std::min(kChunk, cols - x0);
      // buf[j] holds the original value at x0 - r + j (0 outside the row).
      const int left = std::min(r, x0);
      std::memset(buf, 0, static_cast<size_t>(r - left));
      std::memcpy(buf + (r - left), carry + (r - have_carry) + (have_carry - left),
                  static_cast<size_t>(left));
      const int right_avail = std::min(n + r, cols - x0);
      std::memcpy(buf + r, m + x0, static_cast<size_t>(right_avail));
      std::memset(buf + r + right_avail, 0, static_cast<size_t>(n + r - right_avail));
      // Save the originals the next chunk needs before they are overwritten.
      have_carry = std::min(r, x0 + n);
      std::memcpy(carry + (r - have_carry), buf + r + n - have_carry,
                  static_cast<size_t>(have_carry));
      uint8_t* __restrict out = m + x0;
      const uint8_t* __restrict in = buf;
      for (int x = 0; x < n; ++x) out[x] = in[x];
      for (int k = 1; k < size; ++k)
        for (int x = 0; x < n; ++x) out[x] = std::max(out[x], in[x + k]);
    }
  }
  // Vertical pass. When the r rows above fit a stack buffer, their horizontal results are kept
  // there (a ring) and each row becomes the maximum of the saved rows, itself and the r rows
  // below, which are not yet overwritten.
  constexpr int kRingBytes = 16384;
  if (r * cols <= kRingBytes) {
    uint8_t ring[kRingBytes];  // ring[(yy % r) * cols ...] = horizontal result of row yy
    uint8_t own[4096];
    for (int y = 0; y < rows; ++y) {
      uint8_t* __restrict out = mask.ptr<uint8_t>(y);
      for (int x0 = 0; x0 < cols; x0 += 4096) {
        const int n = std::min(4096, cols - x0);
        std::memcpy(own, out + x0, static_cast<size_t>(n));
        for (int yy = std::max(0, y - r); yy < y; ++yy) {
          const uint8_t* __restrict in = ring + (yy % r) * cols + x0;
          for (int x = 0; x < n; ++x) out[x0 + x] = std::max(out[x0 + x], in[x]);
        }
        for (int yy = y + 1; yy <= std::min(rows - 1, y + r); ++yy) {
          const uint8_t* __restrict in = mask.ptr<uint8_t>(yy) + x0;
          for (int x = 0; x < n; ++x) out[x0 + x] = std::max(out[x0 + x], in[x]);
        }
        std::memcpy(ring + (y % r) * cols + x0, own, static_cast<size_t>(n));
      }
    }
    return;
  }
  // Otherwise values are 0 or 255 and bit 0 of an unfinished row is its horizontal result, while
  // bit 7 collects the vertical maximum (255 has it already).
  for (int y = 0; y < rows; ++y) {
    const int y0 = std::max(0, y - r), y1 = std::min(rows - 1, y + r);
    uint8_t* __restrict out = mask.ptr<uint8_t>(y);
    for (int yy = y0; yy <= y1; ++yy) {
      if (yy == y) continue;
      const uint8_t* __restrict in = mask.ptr<uint8_t>(yy);
      for (int x = 0; x < cols; ++x) out[x] = static_cast<uint8_t>(out[x] | ((in[x] & 1u) << 7));
    }
    const int done = y - r;  // no row after y reads row y - r
    if (done >= 0) {
      uint8_t* d = mask.ptr<uint8_t>(done);
      for (int x = 0; x < cols; ++x) d[x] = (d[x] & 0x80u) ? 255 : 0;
    }
  }
  for (int y = std::max(0, rows - r); y < rows; ++y) {
    uint8_t* d = mask.ptr<uint8_t>(y);
    for (int x = 0; x < cols; ++x) d[x] = (d[x] & 0x80u) ? 255 : 0;
  }
}

}  // namespace headloc
