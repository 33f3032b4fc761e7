#include "headloc/monitor/lens_check.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <ostream>
#include <vector>

#include <opencv2/calib3d.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

std::string num(double v) { return significant(v, 3); }

// The grey grid of one image: every stride-th pixel of every stride-th row, or with a map the
// raw pixels it names (BT.601 luma in integer arithmetic, as the other image checks in
// faults.cc), the texture of each sample, and which samples are unmeasured (with a map: read from
// outside the image, or with such a neighbour).
struct Grid {
  int rows = 0, cols = 0;
  std::vector<int> grey, texture, unmeasured;  // row-major, rows x cols
};

int luma(const cv::Mat& image, int y, int x) {
  const std::uint8_t* p =
      image.ptr<std::uint8_t>(y) + static_cast<std::ptrdiff_t>(x) * image.channels();
  return image.channels() >= 3 ? (29 * p[0] + 150 * p[1] + 77 * p[2] + 128) >> 8 : p[0];
}

Grid sample_grid(const cv::Mat& image, int stride, const cv::Mat& map) {
  Grid g;
  g.rows = (image.rows + stride - 1) / stride;
  g.cols = (image.cols + stride - 1) / stride;
  g.grey.resize(static_cast<std::size_t>(g.rows) * g.cols);
  g.texture.assign(g.grey.size(), 0);
  g.unmeasured.assign(g.grey.size(), 0);
  for (int r = 0; r < g.rows; ++r) {
    int* dst = &g.grey[static_cast<std::size_t>(r) * g.cols];
    int* out = &g.unmeasured[static_cast<std::size_t>(r) * g.cols];
    if (map.empty()) {
      for (int c = 0; c < g.cols; ++c) dst[c] = luma(image, r * stride, c * stride);
      continue;
    }
    const cv::Point* at = map.ptr<cv::Point>(r);
    for (int c = 0; c < g.cols; ++c) {
      if (at[c].x < 0) {
        dst[c] = 0;
        out[c] = 1;
      } else {
        dst[c] = luma(image, at[c].y, at[c].x);
      }
    }
  }
  for (int r = 0; r < g.rows; ++r) {
    const std::size_t o = static_cast<std::size_t>(r) * g.cols;
    const int* row = &g.grey[o];
    const int* below = r + 1 < g.rows ? row + g.cols : nullptr;
    int* t = &g.texture[o];
    // In place: column c + 1 and the row below are read before they are written.
    int* out = &g.unmeasured[o];
    const int* out_below = below ? out + g.cols : nullptr;
    for (int c = 0; c < g.cols; ++c) {
      int v = c + 1 < g.cols ? std::abs(row[c + 1] - row[c]) : 0;
      if (below) v += std::abs(below[c] - row[c]);
      t[c] = v;
      out[c] = out[c] || (c + 1 < g.cols && out[c + 1]) || (out_below && out_below[c]);
    }
  }
  return g;
}

// Sums of grey and texture over a window of the grid.
struct WindowSums {
  std::int64_t grey = 0, texture = 0, unmeasured = 0;
};

// Window sums per tile row from column sums and their prefix sums: O(1) per window.
class BandSums {
 public:
  BandSums(const Grid& g, int tile) : tile_(tile), cols_(g.cols) {
    const int bands = g.rows / tile;
    grey_.assign(static_cast<std::size_t>(bands) * (cols_ + 1), 0);
    texture_.assign(grey_.size(), 0);
    unmeasured_.assign(grey_.size(), 0);
    for (int b = 0; b < bands; ++b) {
      const std::size_t o = static_cast<std::size_t>(b) * (cols_ + 1);
      std::vector<std::int64_t> col_grey(cols_, 0), col_texture(cols_, 0), col_out(cols_, 0);
      for (int r = b * tile; r < (b + 1) * tile; ++r) {
        const std::size_t ro = static_cast<std::size_t>(r) * cols_;
        for (int c = 0; c < cols_; ++c) {
          col_grey[c] += g.grey[ro + c];
          col_texture[c] += g.texture[ro + c];
          col_out[c] += g.unmeasured[ro + c];
        }
      }
      for (int c = 0; c < cols_; ++c) {
        grey_[o + c + 1] = grey_[o + c] + col_grey[c];
        texture_[o + c + 1] = texture_[o + c] + col_texture[c];
        unmeasured_[o + c + 1] = unmeasured_[o + c] + col_out[c];
      }
    }
  }
  // The window of tile x tile samples in band b from column c0.
  WindowSums at(int b, int c0) const {
    const std::size_t o = static_cast<std::size_t>(b) * (cols_ + 1);
    return {grey_[o + c0 + tile_] - grey_[o + c0], texture_[o + c0 + tile_] - texture_[o + c0],
            unmeasured_[o + c0 + tile_] - unmeasured_[o + c0]};
  }

 private:
  int tile_, cols_;
  std::vector<std::int64_t> grey_, texture_, unmeasured_;  // per band: prefix sums over columns
};

// The same window by plain summation (the reference the tests compare with).
WindowSums direct_sums(const Grid& g, int tile, int b, int c0) {
  WindowSums s;
  for (int r = b * tile; r < (b + 1) * tile; ++r)
    for (int c = c0; c < c0 + tile; ++c) {
      s.grey += g.grey[static_cast<std::size_t>(r) * g.cols + c];
      s.texture += g.texture[static_cast<std::size_t>(r) * g.cols + c];
      s.unmeasured += g.unmeasured[static_cast<std::size_t>(r) * g.cols + c];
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
      const WindowSums s0 = sums(0, b, j * tile), s1 = sums(1, b, j * tile);
      const double m0 = static_cast<double>(s0.grey), m1 = static_cast<double>(s1.grey);
      // mean grey >= 1 in both, every sample measured
      if (m0 >= area && m1 >= area && s0.unmeasured == 0 && s1.unmeasured == 0) {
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
        if (own.unmeasured > 0) continue;  // not judged
        // Left pixel x is right pixel x - d: the right camera sees a left tile further left, the
        // left camera a right tile further right.
        std::int64_t least_texture = std::numeric_limits<std::int64_t>::max();
        std::int64_t least_grey = least_texture;
        int candidates = 0;
        for (int k = 0; k <= shifts; ++k) {
          const int c = side == 0 ? c0 - k : c0 + k;
          if (c < 0 || c + tile > cols) break;
          const WindowSums s = sums(other, b, c);
          if (s.unmeasured > 0) continue;
          ++candidates;
          least_texture = std::min(least_texture, s.texture);
          least_grey = std::min(least_grey, s.grey);
        }
        if (candidates == 0) continue;  // nothing of the other camera to judge it by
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

LensGrid rectified_lens_grid(const Rig& rig, int stride) {
  require_option(stride >= 1 && stride <= 16, "lens_check.stride", std::to_string(stride),
                 "1 to 16 px");
  LensGrid g;
  g.stride = stride;
  g.image_size = rig.image_size;
  const int rows = (rig.image_size.height + stride - 1) / stride;
  const int cols = (rig.image_size.width + stride - 1) / stride;
  for (int side = 0; side < 2; ++side) {
    // The rectifier's own mapping (Rectifier), full size once, read at the grid's points.
    cv::Mat map_x, map_y;
    cv::initUndistortRectifyMap(cv::Mat(side == 0 ? rig.K1 : rig.K2), side == 0 ? rig.D1 : rig.D2,
                                cv::Mat(side == 0 ? rig.R1 : rig.R2),
                                cv::Mat(side == 0 ? rig.P1 : rig.P2), rig.image_size, CV_32FC1,
                                map_x, map_y);
    cv::Mat map(rows, cols, CV_32SC2);
    for (int r = 0; r < rows; ++r) {
      const float* mx = map_x.ptr<float>(r * stride);
      const float* my = map_y.ptr<float>(r * stride);
      auto* m = map.ptr<cv::Point>(r);
      for (int c = 0; c < cols; ++c) {
        const float x = std::round(mx[c * stride]), y = std::round(my[c * stride]);
        const bool inside = std::isfinite(x) && std::isfinite(y) && x >= 0 && y >= 0 &&
                            x < static_cast<float>(rig.image_size.width) &&
                            y < static_cast<float>(rig.image_size.height);
        m[c] = inside ? cv::Point(static_cast<int>(x), static_cast<int>(y)) : cv::Point(-1, -1);
      }
    }
    g.map[side] = map;
  }
  return g;
}

namespace {

// The two grids of a pair: the raw ones, or the rectified ones of a grid that fits.
std::array<Grid, 2> sample_pair(const cv::Mat& left, const cv::Mat& right,
                                const LensCheckOptions& options, const LensGrid* grid) {
  check_images(left, right);
  const bool rectified = grid != nullptr && !grid->empty();
  if (rectified && (grid->image_size != left.size() || grid->stride != options.stride))
    throw Error("lens check: the rectified grid is for " + std::to_string(grid->image_size.width) +
                "x" + std::to_string(grid->image_size.height) + " images at stride " +
                std::to_string(grid->stride) + ", the pair is " + std::to_string(left.cols) + "x" +
                std::to_string(left.rows) + " at stride " + std::to_string(options.stride));
  const cv::Mat none;
  return {sample_grid(left, options.stride, rectified ? grid->map[0] : none),
          sample_grid(right, options.stride, rectified ? grid->map[1] : none)};
}

}  // namespace

LensObstruction find_lens_obstruction(const cv::Mat& left, const cv::Mat& right,
                                      const LensCheckOptions& options, const LensGrid* grid) {
  Stopwatch watch;
  const std::array<Grid, 2> grids = sample_pair(left, right, options, grid);
  const int tile = options.tile_px / options.stride;
  const BandSums band_sums[2] = {BandSums(grids[0], tile), BandSums(grids[1], tile)};
  LensObstruction out = compare(grids.data(), options,
                                [&](int side, int b, int c0) { return band_sums[side].at(b, c0); });
  out.time_ms = watch.elapsed_ms();
  return out;
}

LensObstruction find_lens_obstruction_reference(const cv::Mat& left, const cv::Mat& right,
                                                const LensCheckOptions& options,
                                                const LensGrid* grid) {
  const std::array<Grid, 2> grids = sample_pair(left, right, options, grid);
  const int tile = options.tile_px / options.stride;
  return compare(grids.data(), options,
                 [&](int side, int b, int c0) { return direct_sums(grids[side], tile, b, c0); });
}

LensCheck::LensCheck(LensCheckOptions options, const Rig* rig) : options_(options) {
  options_.validate();
  if (rig != nullptr && options_.enabled) grid_ = rectified_lens_grid(*rig, options_.stride);
}

std::optional<Fault> LensCheck::update(const cv::Mat& left, const cv::Mat& right) {
  if (!options_.enabled) return std::nullopt;
  const bool fits =
      !grid_.empty() && left.size() == grid_.image_size && right.size() == grid_.image_size;
  last_ = find_lens_obstruction(left, right, options_, fits ? &grid_ : nullptr);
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
