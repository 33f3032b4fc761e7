// The partly-covered-lens check (`lens_obstructed`): is part of one camera's view blocked?
//
// Something on a lens (a finger, dirt, a cable, a label) is out of focus: over the part it covers
// it removes the scene's texture (a dark cover also its light; a bright one, lit from the side or
// a smear, washes it out). It blocks ONE camera; whatever is in the cell (a person, a moved part,
// a light switched on, flicker) is seen by both cameras alike, only shifted horizontally by the
// disparity. So each camera is compared, tile by tile, with the other one:
//
//  - Both images are sampled on a grid (every stride-th pixel of every stride-th row, grey).
//    Per sample, texture t = |g(x + s, y) - g(x, y)| + |g(x, y + s) - g(x, y)| (s = stride).
//    With the rig (LensGrid, what the monitor uses) the grid is the rectified images' (each
//    sample read at the raw pixel the rectification takes it from, nearest), so the two cameras'
//    rows are the same rows of the scene, as the comparison below assumes; without one, the raw
//    images' grid (only right for cameras whose raw rows agree: a real rig turned 1.1 deg between
//    its cameras, docs/monitor.md's OAK-D, parts them by up to 13 px at the edges, and the edges
//    of flat and textured parts then read as covers). A sample the rectification takes from
//    outside the raw image, or whose texture would need one, is unmeasured: a tile with one is
//    not judged, and a window of the other camera with one is not a candidate.
//  - The image is cut into square tiles of tile_px. For a tile T of camera A, its content is seen
//    by camera B shifted horizontally by the disparity d in [0, max_shift_px] (left pixel x is
//    right pixel x - d): B's windows of T's size at every shift (in steps of stride) are the
//    candidates, within B's image. With column sums per tile row these cost O(1) each.
//  - Gain: the cameras' exposures may differ (auto exposure, a covered camera brightening); A's
//    grey and texture are scaled by g = the median over the tiles of mean_B / mean_A at the same
//    place (a cover changes a minority of the tiles, so the median hardly moves).
//  - A tile of A is obstructed when it is flatter than B at EVERY candidate shift,
//        g * texture(T) < texture_ratio * min_d texture_B(T shifted by d),
//    with min_d texture_B >= min_reference_texture (B shows something to compare with there), or
//    darker than B at every shift,
//        g * mean(T) < dark_ratio * min_d mean_B(T shifted by d),  min_d mean_B >=
//        min_reference_mean.
//    The minimum over the shifts makes the comparison safe against any disparity in range: at the
//    true shift B sees what A sees, so an unobstructed tile is never flatter or darker than its
//    own match. A bare (textureless) and bright part of the scene under a bright smear is not seen.
//  - The fault: at least min_share of the tiles of one camera obstructed. Raised on the first such
//    frame (no persistence: FAULT from the first covered frame), held until clear_frames frames in
//    a row are below the share.
// Cost: two grid samplings and the column sums, well under a millisecond at 640x480 (bench/monitor
// monitor_bench BM_LensCheck).
#pragma once

#include <array>
#include <iosfwd>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/safety_state.h"

namespace headloc {

struct LensCheckOptions {
  bool enabled = true;                 // false: no lens_obstructed check at all
  int stride = 4;                      // sampling step, px, [1, 16]
  int tile_px = 40;                    // tile side, px, [4 * stride, 320]
  int max_shift_px = 128;              // largest disparity searched, px, [0, 640]
  double texture_ratio = 0.55;         // obstructed below this share of the other's texture, (0, 1)
  double min_reference_texture = 3.0;  // the other camera's least texture to judge by, grey, > 0
  double dark_ratio = 0.65;            // obstructed below this share of the other's grey, (0, 1)
  double min_reference_mean = 24.0;    // the other camera's least grey to judge by, (0, 255]
  double min_share = 0.04;             // share of one camera's tiles obstructed that raises, (0, 1]
  int clear_frames = 30;               // frames in a row below the share that clear it, [1, 10000]
  void validate() const;
};

// What one pair showed (for the fault detail, logs and tests).
struct LensObstruction {
  int tiles = 0;               // tiles per camera
  int obstructed[2] = {0, 0};  // obstructed tiles of the left [0] and right [1] camera
  int by_texture[2] = {0, 0};  // of those, found by their texture (the rest: by their grey)
  double share[2] = {0, 0};    // obstructed / tiles
  double gain[2] = {1, 1};     // the gain applied to each camera against the other
  double least_texture_ratio[2] = {1, 1};  // lowest judged texture ratio of each camera
  double least_grey_ratio[2] = {1, 1};     // lowest judged grey ratio of each camera
  double time_ms = 0;
};
std::ostream& operator<<(std::ostream& os, const LensObstruction& r);

// Where each camera's grid samples are read in its raw image: for the sample (r, c) of the
// rectified grid (pixel (c * stride, r * stride) of the rectified image), the raw pixel
// K R_i^T P_i^-1 (x, y, 1) with the camera's distortion (cv::initUndistortRectifyMap, as the
// rectifier maps), to the nearest pixel. map[i]: CV_32SC2 (x, y), grid rows x cols, (-1, -1) where
// the rectification reads from outside the raw image; empty: the raw grid.
struct LensGrid {
  int stride = 0;
  cv::Size image_size;
  std::array<cv::Mat, 2> map;
  bool empty() const { return map[0].empty(); }
};
LensGrid rectified_lens_grid(const Rig& rig, int stride);

// One pair of raw images (8-bit BGR or grey, same size), on the raw grid or, with a grid of the
// images' size and the options' stride, on the rectified one. Throws Error for empty, non-8-bit or
// mismatched images, or a grid of another size or stride. Stateless.
LensObstruction find_lens_obstruction(const cv::Mat& left, const cv::Mat& right,
                                      const LensCheckOptions& options,
                                      const LensGrid* grid = nullptr);
// The same by plain summation of every window (no column sums): the reference the tests compare
// find_lens_obstruction with (equal counts and ratios; time_ms is not set).
LensObstruction find_lens_obstruction_reference(const cv::Mat& left, const cv::Mat& right,
                                                const LensCheckOptions& options,
                                                const LensGrid* grid = nullptr);

// The stateful check: raises lens_obstructed on the first pair with a camera over min_share and
// holds it for clear_frames.
class LensCheck {
 public:
  // rig: compare the cameras on its rectified grid (pairs of another size fall back to the raw
  // grid); nullptr: on the raw grid.
  explicit LensCheck(LensCheckOptions options = {}, const Rig* rig = nullptr);
  // Returns the fault while it is active (nullopt when disabled).
  std::optional<Fault> update(const cv::Mat& left, const cv::Mat& right);
  const LensObstruction& last() const { return last_; }
  bool raised() const { return raised_; }
  const LensCheckOptions& options() const { return options_; }

 private:
  LensCheckOptions options_;
  LensGrid grid_;
  LensObstruction last_;
  LensObstruction evidence_;  // the latest pair over the share (for the detail)
  int clean_run_ = 0;
  bool raised_ = false;
};

}  // namespace headloc
