// What the cameras can see: a coverage map of the floor around the hazard (issue 15, item 5).
//
// For every floor cell of a grid in the hazard's floor frame (zones.h: cells of cell_m over the
// zones' extent plus margin_m) and every body-part height h (0.3, 1.0 and 1.8 m: a crouching
// person's back, a standing one's hips, a head), the point P = the cell's centre raised h along
// the floor's normal is "seen" when the monitor's pipeline can measure it:
//  1. in view: P lies in front of both cameras and projects (P1, P2, rectified) inside the part
//     of both images the block matcher covers, (u, v) in the left image and (u - d, v) in the
//     right with d = f B / Z, the SAD window of side B inside both: r <= v <= h-1-r,
//     u <= w-1-r, u - d >= r with r = block / 2 (sad_reference.cc: C(x, y, d) is defined there);
//  2. in range: d <= max_disparity - 1 (nearer than f B / (N - 1) the engine finds no match);
//  3. not hidden in the left view: the learned background's depth at P's pixel (the nearest of
//     the four sampling points around it: at a silhouette, the stricter side) is not nearer than
//     P by more than occlusion_tolerance_m;
//  4. not hidden in the right view, checked from the left background with the rectified pair's
//     row geometry: the right camera's ray to P lies in the epipolar plane of P's row, so it
//     crosses left pixel (x, v) at disparity x - (u - d). A background surface point at left
//     column x > u covers P in the right image when it is nearer than the ray there by more than
//     the tolerance: its right-image column x - d_bg(x) is then left of P's own, u - d. The scan
//     runs over the sampling points of P's row from u to (u - d) + max_disparity - 1.
// A background sampling point with no depth (+inf: fewer than half the learning frames measured
// it) among those four makes P "unknown", which counts as not seen (a doubt is the stricter
// state); in the right view's scan such a point hides nothing.
//
// What it cannot see, and so does not model:
//  - surfaces the left camera does not see: what is hidden behind another surface in the left
//    view, what lies right of the left image (the right camera sees a little more there), and
//    anything nearer than f B / (N - 1) (not in the background at all): they do not hide points
//    in the right view, so the map may call such points seen;
//  - a thin object (< the background's stride) or one the learned background smoothed away;
//  - wrong near disparities in the background (a repetitive texture the matcher aliases) hide
//    points that are seen: the map errs on the strict side there;
//  - the right ray passing behind a narrow object (a pole) without touching it is counted as
//    hidden (the left view cannot tell), the safe side;
//  - a person's own extent: P is one point per cell; a body part near a cell's edge may be in
//    view while its centre is not (and the other way round);
//  - moving or new objects after the background was learned, lighting, texture: a seen point is
//    one whose disparity can be measured, not one that will be.
// Without a background (none learned yet) steps 3 and 4 are skipped: the map is the view and
// range only, and occlusion_checked is false.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/zones.h"

namespace headloc {

struct CoverageOptions {
  double cell_m = 0.10;   // floor cell side, metres, [0.02, 1]
  double margin_m = 0.5;  // the grid covers the zones plus this, metres, [0, 10]
  std::vector<double> heights_m{0.3, 1.0, 1.8};  // body-part heights above the floor, metres,
                                                 // each (0, 3], at least one, at most 8
  int max_disparity = 64;  // the engine's search range N: disparities 0..N-1 (DisparityOptions)
  int block = 9;           // the engine's SAD window side B, odd, [3, 15]
  int edge_margin_px = 0;  // pixels at each image edge treated as out of view beyond B / 2, >= 0
  // A background surface nearer than P by more than this hides P, metres, (0, 2]. Chosen on the
  // rendered commissioning cell (docs/commissioning.md, "The coverage map").
  double occlusion_tolerance_m = 0.05;
  // Throws OptionError naming the field and the value.
  void validate() const;
};

// Why a point is or is not seen (the steps of the header comment).
enum class CellView : std::uint8_t {
  kSeen = 0,
  kOutOfView = 1,    // behind a camera or outside the matched part of either image (step 1)
  kTooNear = 2,      // nearer than the engine's search range (step 2)
  kHiddenLeft = 3,   // a static surface in front of it in the left view (step 3)
  kHiddenRight = 4,  // a static surface covers it in the right view (step 4)
  kUnknown = 5,      // the background has no depth at its pixel (counts as not seen)
};
std::string_view to_string(CellView view);
// One character per view for compact maps: s o n l r u.
char view_code(CellView view);
// kOutOfView and kTooNear: the cameras cannot see it at all (the rest: static objects hide it).
inline bool out_of_view(CellView v) { return v == CellView::kOutOfView || v == CellView::kTooNear; }

// Steps 1 and 2 for one point of the left rectified frame: kSeen, kOutOfView or kTooNear.
CellView image_view_of(const Rig& rig, const CoverageOptions& options, const cv::Vec3d& p_left);

// Steps 1-4 for single points (the background's depth prepared once).
class CoverageView {
 public:
  // background may be null (steps 3 and 4 skipped). Its image size must be the rig's (Error).
  CoverageView(const Rig& rig, const BackgroundModel* background, const CoverageOptions& options);
  CellView classify(const cv::Vec3d& p_left) const;
  bool occlusion_checked() const { return !depth_.empty(); }

 private:
  Rig rig_;
  CoverageOptions options_;
  int stride_ = 4;
  cv::Mat depth_;  // CV_64F background depth Z per sampling point, metres (+inf: unknown)
};

// The map: cell (row, col) has its centre at floor point (x0_m + (col + 0.5) cell_m,
// y0_m + (row + 0.5) cell_m) of the hazard's FloorFrame (x: the camera's right, y: away from it),
// computed as ((col0 + col) + 0.5) cell_m + (x0_m - col0 cell_m) (and the same for y): on the
// grids of compute_coverage (x0_m = col0 cell_m, a whole number of cells) a cell's centre is then
// the same double whatever the grid's extent, so a zone holds the same cells on the map of any
// zones (the setup page's, the start-up check's; web/setup/setup.js computes it the same way).
struct CoverageMap {
  double cell_m = 0.1;
  double x0_m = 0, y0_m = 0;  // the grid's corner, floor frame, metres
  int col0 = 0, row0 = 0;     // the corner in whole cells (compute_coverage); 0 for other grids
  int cols = 0, rows = 0;
  std::vector<double> heights_m;
  std::vector<cv::Mat> views;  // per height: CV_8UC1 rows x cols of CellView values
  cv::Vec4d floor{0, -1, 0, 1};
  cv::Vec3d hazard_left{0, 0, 0};
  cv::Vec2d camera_foot_xy{0, 0};  // the left camera's foot, floor frame, metres
  bool occlusion_checked = false;  // a background was given (steps 3 and 4 ran)
  double time_ms = 0;

  cv::Vec2d cell_center(int row, int col) const;
  // The cell's centre raised by heights_m[height], left rectified frame.
  cv::Vec3d point_left(int height, int row, int col) const;
  CellView view(int height, int row, int col) const;
  bool seen(int height, int row, int col) const {
    return view(height, row, col) == CellView::kSeen;
  }
  // The index of heights_m within 1 mm of height_m; -1 if none.
  int height_index(double height_m) const;
};

// The grid over the zones (discs: their radius around the hazard; boxes: their rectangle) plus
// options.margin_m, cell edges on multiples of cell_m, with every cell classified at every height.
// background may be null (see above). Throws OptionError for bad options.
CoverageMap compute_coverage(const Rig& rig, const cv::Vec4d& floor, const cv::Vec3d& hazard_left,
                             const std::vector<Zone>& zones, const BackgroundModel* background,
                             const CoverageOptions& options = {});

// One zone's cells (those whose centre lies inside it) and how many are not seen, per height.
struct ZoneCoverage {
  std::string name;
  ZoneKind kind = ZoneKind::kStop;
  int cells = 0;
  std::vector<int> unseen;       // per height of the map
  std::vector<int> out_of_view;  // of them, out of view or too near (the rest hidden or unknown)
  double uncovered_share(int height) const;
};
std::vector<ZoneCoverage> zone_coverage(const CoverageMap& map, const std::vector<Zone>& zones);

// Where a zone's unseen cells are at one height: their floor distances from the hazard and the
// direction of their mean bearing as seen from the hazard.
struct BlindPart {
  int cells = 0, out_of_view = 0, hidden = 0;
  double min_distance_m = 0, max_distance_m = 0;  // cell centres' floor distance from the hazard
  cv::Vec2d mean_xy{0, 0};                        // their mean, floor frame, metres
  // "towards the camera", "away from the camera", "to the camera's left", "to the camera's right"
  // (the sector of their mean bearing against the bearing of the camera's foot), or "all around
  // the hazard" when the bearings do not agree (mean resultant length below 0.3); "" when none.
  std::string direction;
};
BlindPart blind_part(const CoverageMap& map, const Zone& zone, int height);

// "stop zone 'danger': 38% of its floor not seen at 1.0 m (30% out of the cameras' view, 8%
// hidden behind static objects), within 0.0-1.6 m of the hazard, towards the camera"
std::string describe_blind_part(const ZoneCoverage& zone, const BlindPart& blind, double height_m);

// The start-up check of the stop zones (config `coverage` section).
struct CoverageCheckOptions {
  // A stop zone with a larger share of its floor cells not seen at check_height_m is refused, or
  // only warned about with warn_only; [0, 1]. 5%: the floor a machine stands on at the hazard is
  // not seen and need not be (the rendered commissioning cell's robot base is 3% of its 1.6 m
  // stop zone); floor beyond that is floor a person can stand on unseen.
  double max_uncovered_stop_share = 0.05;
  bool warn_only = false;       // true: run anyway, with a warning and a `coverage_blind` event
  double check_height_m = 1.0;  // the body-part height checked, one of CoverageOptions::heights_m
  void validate() const;
};

struct CoverageCheck {
  std::vector<ZoneCoverage> zones;  // every zone
  std::vector<std::string> blind;   // one describe_blind_part() per stop zone over the limit
  bool passed() const { return blind.empty(); }
};
// Throws Error when check_height_m is not one of the map's heights.
CoverageCheck check_coverage(const CoverageMap& map, const std::vector<Zone>& zones,
                             const CoverageCheckOptions& options);

// The per-zone shares, one line per zone ("zone 'danger' (stop, 804 cells): not seen 31.2% at
// 0.3 m, 2.9% at 1.0 m, 0.0% at 1.8 m"), and whether occlusion was checked.
std::string coverage_report(const CoverageMap& map, const std::vector<Zone>& zones);

// The map as JSON for a web page: {"cell_m", "x0_m", "y0_m", "col0", "row0", "cols", "rows",
// "heights_m", "occlusion_checked", "camera_foot_xy", "views": [[row strings of view_code()] per
// height], "zones": [{"name", "kind", "cells", "uncovered_share": [per height],
// "out_of_view_share": [per height]}]}; row 0 is the row nearest y0_m (the camera's side). cell_m,
// x0_m and y0_m are the map's doubles unrounded (printed to round-trip), so that a reader computes
// each cell's centre as CoverageMap::cell_center does, to the last bit; the shares are rounded to 4
// decimals.
nlohmann::ordered_json coverage_json(const CoverageMap& map, const std::vector<Zone>& zones);

// The bird's-eye picture: one panel per height (the camera's side at the bottom, x to the right),
// cells coloured seen / out of view / hidden / unknown, the zones' outlines, the hazard (a
// cross), the bearing of the camera's foot, a 1 m scale bar and a legend. px_per_cell in [1, 32].
cv::Mat draw_coverage_map(const CoverageMap& map, const std::vector<Zone>& zones,
                          int px_per_cell = 4);

std::ostream& operator<<(std::ostream& os, CellView view);

}  // namespace headloc
