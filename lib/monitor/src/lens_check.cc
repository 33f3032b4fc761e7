#include "headloc/monitor/lens_check.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <ostream>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

std::string num(double v) { return significant(v, 3); }

// The grey grid of one image: every stride-th pixel of every stride-th row (BT.601 luma in integer
// arithmetic, as the other image checks in faults.cc), and the texture of each sample.
struct Grid {
  int rows = 0, cols = 0;
  std::vector<int> grey, texture;  // row-major, rows x cols
};

Grid sample_grid(const cv::Mat& image, int stride) {
  Grid g;
  g.rows = (image.rows + stride - 1) / stride;
  g.cols = (image.cols + stride - 1) / stride;
  g.grey.resize(static_cast<std::size_t>(g.rows) * g.cols);
  g.texture.assign(g.grey.size(), 0);
  const int channels = image.channels();
  for (int r = 0; r < g.rows; ++r) {
    const std::uint8_t* src = image.ptr<std::uint8_t>(r * stride);
    int* dst = &g.grey[static_cast<std::size_t>(r) * g.cols];
    for (int c = 0; c < g.cols; ++c) {
      const std::uint8_t* p = src + static_cast<std::ptrdiff_t>(c) * stride * channels;
      dst[c] = channels >= 3 ? (29 * p[0] + 150 * p[1] + 77 * p[2] + 128) >> 8 : p[0];
    }
  }
  for (int r = 0; r < g.rows; ++r) {
    const int* row = &g.grey[static_cast<std::size_t>(r) * g.cols];
    const int* below = r + 1 < g.rows ? row + g.cols : nullptr;
    int* t = &g.texture[static_cast<std::size_t>(r) * g.cols];
    for (int c = 0; c < g.cols; ++c) {
      int v = c + 1 < g.cols ? std::abs(row[c + 1] - row[c]) : 0;
      if (below) v += std::abs(below[c] - row[c]);
      t[c] = v;
    }
  }
  return g;
}

// Sums of grey and texture over a window of the grid.
struct WindowSums {
  std::int64_t grey = 0, texture = 0;
};

// Window sums per tile row from column sums and their prefix sums: O(1) per window.
class BandSums {
 public:
  BandSums(const Grid& g, int tile) : tile_(tile), cols_(g.cols) {
    const int bands = g.rows / tile;
    grey_.assign(static_cast<std::size_t>(bands) * (cols_ + 1), 0);
    texture_.assign(grey_.size(), 0);
    for (int b = 0; b < bands; ++b) {
      std::int64_t* pg = &grey_[static_cast<std::size_t>(b) * (cols_ + 1)];
      std::int64_t* pt = &texture_[static_cast<std::size_t>(b) * (cols_ + 1)];
      std::vector<std::int64_t> col_grey(cols_, 0), col_texture(cols_, 0);
      for (int r = b * tile; r < (b + 1) * tile; ++r) {
        const int* gr = &g.grey[static_cast<std::size_t>(r) * cols_];
        const int* tr = &g.texture[static_cast<std::size_t>(r) * cols_];
        for (int c = 0; c < cols_; ++c) {
          col_grey[c] += gr[c];
          col_texture[c] += tr[c];
        }
      }
      for (int c = 0; c < cols_; ++c) {
        pg[c + 1] = pg[c] + col_grey[c];
        pt[c + 1] = pt[c] + col_texture[c];
      }
    }
  }
  // The window of tile x tile samples in band b from column c0.
  WindowSums at(int b, int c0) const {
    const std::size_t o = static_cast<std::size_t>(b) * (cols_ + 1);
    return {grey_[o + c0 + tile_] - grey_[o + c0], texture_[o + c0 + tile_] - texture_[o + c0]};
  }

 private:
  int tile_, cols_;
  std::vector<std::int64_t> grey_, texture_;  // per band: prefix sums over the columns
};

// The same window by plain summation (the reference the tests compare with).
WindowSums direct_sums(const Grid& g, int tile, int b, int c0) {
  WindowSums s;
  for (int r = b * tile; r < (b + 1) * tile; ++r)
    for (int c = c0; c < c0 + tile; ++c) {
      s.grey += g.grey[static_cast<std::size_t>(r) * g.cols + c];
      s.texture += g.texture[static_cast<std::size_t>(r) * g.cols + c];
    }
  return s;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

void check_images(const cv::Mat& left, const cv::Mat& right) {
  for (const cv::Mat* m : {&left, &right})
    if (m->empty() || m->depth() != CV_8U)
      throw Error(std::string("lens check: the ") + (m == &left ? "left" : "right") +
                  " image is empty or not 8-bit");
  if (left.size() != right.size())
    throw Error("lens check: the left and right images differ in size");
}

// The whole comparison; sums(grid, band, column) gives a window's sums.
template <typename Sums>
LensObstruction compare(const Grid* grids, const LensCheckOptions& o, const Sums& sums) {
  LensObstruction out;
  const int tile = o.tile_px / o.stride;
  const int shifts = o.max_shift_px / o.stride;
  const int bands = grids[0].rows / tile, tiles_x = grids[0].cols / tile;
  const int cols = grids[0].cols;
  out.tiles = bands * tiles_x;
  if (out.tiles == 0) return out;
  const double area = static_cast<double>(tile) * tile;
  // The gain: the median over the tiles of the ratio of the two cameras' tile means at the same
  // place (a cover changes a minority of the tiles, so it barely moves the median; the median of
  // each camera's own means would follow a large dark cover and hide it).
  std::vector<double> ratios[2];
  for (int b = 0; b < bands; ++b)
    for (int j = 0; j < tiles_x; ++j) {
      const double m0 = static_cast<double>(sums(0, b, j * tile).grey);
      const double m1 = static_cast<double>(sums(1, b, j * tile).grey);
      if (m0 >= area && m1 >= area) {  // mean grey >= 1 in both
        ratios[0].push_back(m1 / m0);
        ratios[1].push_back(m0 / m1);
      }
    }
  for (int side = 0; side < 2; ++side) {
    const int other = 1 - side;
    // A's values in B's scale; a (nearly) black pair is the black check's, not a gain.
    out.gain[side] = ratios[side].empty() ? 1.0 : std::clamp(median(ratios[side]), 0.2, 5.0);
    double least = std::numeric_limits<double>::infinity(), least_grey_ratio = least;
    for (int b = 0; b < bands; ++b)
      for (int j = 0; j < tiles_x; ++j) {
        const int c0 = j * tile;
        const WindowSums own = sums(side, b, c0);
        // Left pixel x is right pixel x - d: the right camera sees a left tile further left, the
        // left camera a right tile further right.
        std::int64_t least_texture = std::numeric_limits<std::int64_t>::max();
        std::int64_t least_grey = least_texture;
        for (int k = 0; k <= shifts; ++k) {
          const int c = side == 0 ? c0 - k : c0 + k;
          if (c < 0 || c + tile > cols) break;
          const WindowSums s = sums(other, b, c);
          least_texture = std::min(least_texture, s.texture);
          least_grey = std::min(least_grey, s.grey);
        }
        const double ref_texture = static_cast<double>(least_texture) / area;
        const double ref_grey = static_cast<double>(least_grey) / area;
        const double texture = out.gain[side] * static_cast<double>(own.texture) / area;
        const double grey = out.gain[side] * static_cast<double>(own.grey) / area;
        bool obstructed = false;
        if (ref_texture >= o.min_reference_texture) {
          least = std::min(least, texture / ref_texture);
          if (texture < o.texture_ratio * ref_texture) {
            obstructed = true;
            ++out.by_texture[side];
          }
        }
        if (ref_grey >= o.min_reference_mean) {
          least_grey_ratio = std::min(least_grey_ratio, grey / ref_grey);
          if (!obstructed && grey < o.dark_ratio * ref_grey) obstructed = true;
        }
        if (obstructed) ++out.obstructed[side];
      }
    out.share[side] = static_cast<double>(out.obstructed[side]) / out.tiles;
    out.least_texture_ratio[side] = std::isfinite(least) ? least : 1.0;
    out.least_grey_ratio[side] = std::isfinite(least_grey_ratio) ? least_grey_ratio : 1.0;
  }
  return out;
}

}  // namespace

void LensCheckOptions::validate() const {
  require_option(stride >= 1 && stride <= 16, "lens_check.stride", std::to_string(stride),
                 "1 to 16 px");
  require_option(tile_px >= 4 * stride && tile_px <= 320, "lens_check.tile_px",
                 std::to_string(tile_px),
                 "4 x lens_check.stride (" + std::to_string(4 * stride) + ") to 320 px");
  require_option(max_shift_px >= 0 && max_shift_px <= 640, "lens_check.max_shift_px",
                 std::to_string(max_shift_px), "0 to 640 px");
  require_option(texture_ratio > 0 && texture_ratio < 1, "lens_check.texture_ratio",
                 num(texture_ratio), "a ratio in (0, 1)");
  require_option(min_reference_texture > 0 && std::isfinite(min_reference_texture),
                 "lens_check.min_reference_texture", num(min_reference_texture),
                 "a positive grey difference");
  require_option(dark_ratio > 0 && dark_ratio < 1, "lens_check.dark_ratio", num(dark_ratio),
                 "a ratio in (0, 1)");
  require_option(min_reference_mean > 0 && min_reference_mean <= 255,
                 "lens_check.min_reference_mean", num(min_reference_mean), "(0, 255] grey");
  require_option(min_share > 0 && min_share <= 1, "lens_check.min_share", num(min_share),
                 "a share in (0, 1]");
  require_option(clear_frames >= 1 && clear_frames <= 10000, "lens_check.clear_frames",
                 std::to_string(clear_frames), "1 to 10000 frames");
}

std::ostream& operator<<(std::ostream& os, const LensObstruction& r) {
  return os << "{tiles " << r.tiles << ", left " << r.obstructed[0] << " (" << r.by_texture[0]
            << " by texture, least ratio " << num(r.least_texture_ratio[0]) << ", gain "
            << num(r.gain[0]) << "), right " << r.obstructed[1] << " (" << r.by_texture[1]
            << " by texture, least ratio " << num(r.least_texture_ratio[1]) << ", gain "
            << num(r.gain[1]) << ")}";
}

LensObstruction find_lens_obstruction(const cv::Mat& left, const cv::Mat& right,
                                      const LensCheckOptions& options) {
  Stopwatch watch;
  check_images(left, right);
  const Grid grids[2] = {sample_grid(left, options.stride), sample_grid(right, options.stride)};
  const int tile = options.tile_px / options.stride;
  const BandSums band_sums[2] = {BandSums(grids[0], tile), BandSums(grids[1], tile)};
  LensObstruction out =
      compare(grids, options, [&](int side, int b, int c0) { return band_sums[side].at(b, c0); });
  out.time_ms = watch.elapsed_ms();
  return out;
}

LensObstruction find_lens_obstruction_reference(const cv::Mat& left, const cv::Mat& right,
                                                const LensCheckOptions& options) {
  check_images(left, right);
  const Grid grids[2] = {sample_grid(left, options.stride), sample_grid(right, options.stride)};
  const int tile = options.tile_px / options.stride;
  return compare(grids, options,
                 [&](int side, int b, int c0) { return direct_sums(grids[side], tile, b, c0); });
}

LensCheck::LensCheck(LensCheckOptions options) : options_(options) { options_.validate(); }

std::optional<Fault> LensCheck::update(const cv::Mat& left, const cv::Mat& right) {
  if (!options_.enabled) return std::nullopt;
  last_ = find_lens_obstruction(left, right, options_);
  const bool over = std::max(last_.share[0], last_.share[1]) >= options_.min_share;
  if (over) {
    evidence_ = last_;
    raised_ = true;
    clean_run_ = 0;
  } else if (raised_ && ++clean_run_ >= options_.clear_frames) {
    raised_ = false;
    clean_run_ = 0;
  }
  if (!raised_) return std::nullopt;
  const int side = evidence_.share[1] > evidence_.share[0] ? 1 : 0;
  std::string detail = std::string(side == 0 ? "left" : "right") +
                       " lens obstructed: " + std::to_string(evidence_.obstructed[side]) + " of " +
                       std::to_string(evidence_.tiles) + " tiles (" +
                       num(100 * evidence_.share[side]) + "%, limit " +
                       num(100 * options_.min_share) +
                       "%) flatter or darker than the other camera at every shift";
  if (!over)
    detail += "; held until " + std::to_string(options_.clear_frames) + " clear frames in a row (" +
              std::to_string(clean_run_) + " so far)";
  return Fault{FaultCode::kLensObstructed, detail};
}

}  // namespace headloc
