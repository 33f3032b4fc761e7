// The coverage map (lib/monitor coverage.h) against the renderer's truth, on rendered cells
// (docs/commissioning.md, "The coverage map"; issue 15 item 5):
//  1. renders the cell's empty replay (the marker at the robot base, no board), a rig without a
//     floor and a config with three disc zones around the hazard;
//  2. runs the documented steps through run_monitor_app and the real pipeline:
//     --locate-hazard-marker 7 (writes the hazard), then --learn-background (fits the floor into
//     the rig, learns the background, prints the coverage and draws its picture);
//  3. computes the map from those files (the measured rig floor, hazard and background) and the
//     truth for the same cells from the renderer's geometry: the true floor and marker centre, the
//     same image rule (both images' matched part, the engine's range), and ray casting from both
//     camera centres against the scene's static surfaces (SyntheticStaticGeometry);
//  4. prints the share of cells where the two agree, per height (all grid cells, and the stop
//     zone's), the disagreements by kind, and with --sweep the agreement for other tolerances.
//
//   monitor-coverage-eval --out DIR [--cell commissioning|high|low] [--frames 3]
//                         [--tolerance-m 0.15] [--sweep] [--truth-picture F.png]
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "../tests/common/commissioning_cell.h"
#include "common/cli.h"
#include "coverage_check.h"
#include "headloc/core/error.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/coverage.h"
#include "headloc/testing/synthetic_scene.h"
#include "monitor_app.h"

namespace fs = std::filesystem;
using namespace headloc;
using namespace headloc::testing_commission;

namespace {

// The cells: the (the commissioning cell: 2.2 m, 25 deg, the robot's base only), and two
// other mountings with a cabinet and a crate beside the hazard that hide part of the floor.
SyntheticSceneOptions cell_for(const std::string& name) {
  CellOptions c;
  c.board = false;
  SyntheticSceneOptions o = cell_options(c);
  if (name == "commissioning") return o;
  SyntheticBox cabinet;  // in front of the hazard, to its left, as the camera sees it
  cabinet.floor_xy_m = {-0.2, 2.9};
  cabinet.size_m = {0.7, 0.45, 1.5};
  cabinet.texture_index = 4;
  SyntheticBox crate;  // a low one to its right
  crate.floor_xy_m = {2.0, 3.3};
  crate.size_m = {0.6, 0.6, 0.5};
  crate.yaw_rad = 0.3;
  crate.texture_index = 5;
  o.boxes.push_back(cabinet);
  o.boxes.push_back(crate);
  if (name == "high") {
    o.camera_height_m = 2.6;
    o.tilt_rad = 35.0 * CV_PI / 180.0;
    return o;
  }
  if (name == "low") {
    o.camera_height_m = 1.8;
    o.tilt_rad = 15.0 * CV_PI / 180.0;
    return o;
  }
  throw OptionError("--cell = " + name + ": expected commissioning, high or low");
}

struct Agreement {
  int cells = 0, agree = 0;
  int map_seen_truth_not = 0;  // the map claims a view the cameras do not have (unsafe side)
  int map_not_truth_seen = 0;  // the map is stricter than the truth
  double share() const { return cells ? static_cast<double>(agree) / cells : 0.0; }
};

// The truth of the map's cells: the same floor coordinates, in the true floor frame.
CoverageMap truth_map(const CoverageMap& map, const Rig& true_rig, const cv::Vec4d& true_floor,
                      const cv::Vec3d& true_hazard, const SyntheticStaticGeometry& geometry,
                      const CoverageOptions& options) {
  CoverageMap t = map;
  t.floor = true_floor;
  t.hazard_left = true_hazard;
  t.camera_foot_xy = FloorFrame(true_floor, true_hazard).to_floor(cv::Vec3d(0, 0, 0));
  t.occlusion_checked = true;
  for (size_t h = 0; h < t.heights_m.size(); ++h) {
    t.views[h] = cv::Mat(t.rows, t.cols, CV_8UC1);
    for (int r = 0; r < t.rows; ++r)
      for (int c = 0; c < t.cols; ++c) {
        const cv::Vec3d p = t.point_left(static_cast<int>(h), r, c);
        CellView v = image_view_of(true_rig, options, p);
        if (v == CellView::kSeen && !geometry.visible_from_left(p)) v = CellView::kHiddenLeft;
        if (v == CellView::kSeen && !geometry.visible_from_right(p)) v = CellView::kHiddenRight;
        t.views[h].at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(v);
      }
  }
  return t;
}

Agreement agreement(const CoverageMap& map, const CoverageMap& truth, int h, const Zone* zone) {
  Agreement a;
  for (int r = 0; r < map.rows; ++r)
    for (int c = 0; c < map.cols; ++c) {
      if (zone && !zone_contains(*zone, map.cell_center(r, c))) continue;
      ++a.cells;
      const bool m = map.seen(h, r, c), t = truth.seen(h, r, c);
      if (m == t)
        ++a.agree;
      else if (m)
        ++a.map_seen_truth_not;
      else
        ++a.map_not_truth_seen;
    }
  return a;
}

// The command line.
struct EvalArgs {
  std::string out, cell = "commissioning", truth_picture;
  int frames = 3;
  double tolerance = CoverageOptions{}.occlusion_tolerance_m;
  bool sweep = false;
};

// False after --help.
bool parse_args(int argc, char** argv, EvalArgs& a) {
  namespace po = boost::program_options;
  po::options_description desc("options");
  desc.add_options()("out", po::value(&a.out)->required(), "folder to write (created)")(
      "cell", po::value(&a.cell)->default_value(a.cell), "commissioning, high or low")(
      "frames", po::value(&a.frames)->default_value(a.frames), "replay pairs of the empty cell")(
      "tolerance-m", po::value(&a.tolerance)->default_value(a.tolerance),
      "the map's occlusion tolerance, metres")("sweep", po::bool_switch(&a.sweep),
                                               "also report other tolerances")(
      "truth-picture", po::value(&a.truth_picture), "PNG of the truth's map");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm,
                               "monitor-coverage-eval --out DIR [--cell NAME] [--frames N] "
                               "[--tolerance-m M] [--sweep] [--truth-picture F]"))
    return false;
  require_option(a.frames >= 1 && a.frames <= 100, "--frames", std::to_string(a.frames), "1..100");
  return true;
}

struct RenderedCell {
  Rig true_rig;
  cv::Vec3d marker;  // the marker's centre, left rectified frame (the true hazard)
};

// Step 1: the empty replay, the rig without a floor, the config with a placeholder hazard.
RenderedCell render_cell(const SyntheticSceneOptions& scene_options, int frames,
                         const fs::path& dir) {
  fs::remove_all(dir / "replay");
  fs::create_directories(dir);
  ReplayRecorder rec(dir / "replay");
  RenderedCell cell;
  for (int i = 0; i < frames; ++i) {
    SyntheticSceneOptions o = scene_options;
    o.seed = 100 + static_cast<std::uint64_t>(i);
    const SyntheticScene s = render_scene(o, textures());
    cell.true_rig = s.rig;
    cell.marker = s.posters.back().center_left;
    rec.write(StereoFrame{s.left, s.right, 1000000000LL + i * 33333333LL,
                          1000000000LL + i * 33333333LL, "", 0, std::nullopt});
  }
  Rig rig = cell.true_rig;
  rig.floor_plane.reset();
  rig.camera_height.reset();
  write_rig(rig, dir / "rig.yml");
  fs::remove(dir / "rig.yml.bak");
  fs::remove(dir / "background.yml");
  std::ofstream(dir / "cell.yml")
      << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR << "/models/skin_default.yml\n"
      << "background: background.yml\n"
      << "hazard: [0, 0, 3]   # step 2 (--locate-hazard-marker) writes it\n"
      << "zones:\n"
      << "  - {name: approach, kind: warning, distance_m: 2.6}\n"
      << "  - {name: near, kind: slow, distance_m: 2.0}\n"
      << "  - {name: danger, kind: stop, distance_m: 1.6}\n"
      << "presence: {learn_frames: " << frames << "}\n";
  return cell;
}

// Step 2: --locate-hazard-marker, then --learn-background, as the docs run them. Returns the log.
std::string run_documented_steps(const fs::path& dir, int frames) {
  MonitorAppOptions mo;
  mo.config = dir / "cell.yml";
  mo.replay = dir / "replay";
  mo.commission.locate_hazard_marker = kMarkerId;
  mo.commission.marker_side_m = kMarkerSideM;
  mo.commission.marker_frames = frames;
  std::ostringstream log;
  run_monitor_app(mo, log);
  mo.commission.locate_hazard_marker = -1;
  mo.learn_background = true;
  mo.commission.coverage_picture = dir / "coverage.png";
  run_monitor_app(mo, log);
  std::ofstream(dir / "steps.txt") << log.str();
  return log.str();
}

// Step 4 for one height: the agreement over all cells, the stop zone's and the view-only map's.
void print_height(const CoverageMap& map, const CoverageMap& view_only, const CoverageMap& truth,
                  const std::vector<Zone>& zones, const Zone* stop, int h) {
  const Agreement all = agreement(map, truth, h, nullptr);
  const Agreement in_stop = agreement(map, truth, h, stop);
  const Agreement geometric = agreement(view_only, truth, h, nullptr);
  const std::vector<ZoneCoverage> zm = zone_coverage(map, zones);
  const std::vector<ZoneCoverage> zt = zone_coverage(truth, zones);
  double stop_map = 0, stop_truth = 0;
  for (size_t z = 0; z < zm.size(); ++z)
    if (zm[z].kind == ZoneKind::kStop)
      stop_map = zm[z].uncovered_share(h), stop_truth = zt[z].uncovered_share(h);
  std::cout << "  at " << fixed(map.heights_m[static_cast<size_t>(h)], 1) << " m: agree "
            << percent(all.share(), 1) << " of " << all.cells << " cells (map seen where truth not "
            << all.map_seen_truth_not << ", map not where truth seen " << all.map_not_truth_seen
            << "); stop zone " << percent(in_stop.share(), 1) << " of " << in_stop.cells
            << " (unseen: map " << percent(stop_map, 1) << ", truth " << percent(stop_truth, 1)
            << "); view only (no background) " << percent(geometric.share(), 1) << "\n";
}

// Steps 3 and 4: the map from the files the steps wrote, the truth, and their agreement.
void compare_with_truth(const EvalArgs& a, const SyntheticSceneOptions& scene_options,
                        const RenderedCell& cell, const std::string& log) {
  const fs::path dir = a.out;
  const MonitorConfig config = read_monitor_config(dir / "cell.yml");
  const Rig measured_rig = read_rig(dir / "rig.yml");
  if (!measured_rig.floor_plane) throw Error("the floor was not fitted: " + log);
  const cv::Vec4d& floor = *measured_rig.floor_plane;
  const cv::Vec4d& true_floor = *cell.true_rig.floor_plane;
  const BackgroundModel background = read_background(dir / "background.yml");
  CoverageOptions options = monitor_coverage_options(config);
  const SyntheticStaticGeometry geometry(scene_options, textures());
  const Zone* stop = nullptr;
  for (const Zone& z : config.zones)
    if (z.kind == ZoneKind::kStop) stop = &z;
  std::cout << "cell " << a.cell << ": camera " << fixed(scene_options.camera_height_m, 2)
            << " m, pitch " << fixed(scene_options.tilt_rad * 180 / CV_PI, 1) << " deg; hazard "
            << fixed(1000 * cv::norm(config.hazard_left - cell.marker), 1)
            << " mm off the truth, floor " << fixed(plane_angle_deg(floor, true_floor), 2)
            << " deg and " << fixed(1000 * (floor[3] - true_floor[3]), 0) << " mm off\n";
  std::vector<double> tolerances{a.tolerance};
  if (a.sweep) tolerances = {0.03, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5};
  for (double tol : tolerances) {
    options.occlusion_tolerance_m = tol;
    const CoverageMap map = compute_coverage(measured_rig, floor, config.hazard_left, config.zones,
                                             &background, options);
    const CoverageMap view_only =
        compute_coverage(measured_rig, floor, config.hazard_left, config.zones, nullptr, options);
    const CoverageMap truth =
        truth_map(map, cell.true_rig, true_floor, cell.marker, geometry, options);
    std::cout << "tolerance " << fixed(tol, 2) << " m, " << map.cols << " x " << map.rows
              << " cells of " << fixed(map.cell_m, 2) << " m (map " << fixed(map.time_ms, 1)
              << " ms):\n";
    for (size_t h = 0; h < map.heights_m.size(); ++h)
      print_height(map, view_only, truth, config.zones, stop, static_cast<int>(h));
    if (tol == a.tolerance && !a.truth_picture.empty())
      save_image(a.truth_picture, draw_coverage_map(truth, config.zones));
  }
}

}  // namespace

int main(int argc, char** argv) {
  return app::run_main("monitor-coverage-eval", [&] {
    EvalArgs a;
    if (!parse_args(argc, argv, a)) return 0;
    const SyntheticSceneOptions scene_options = cell_for(a.cell);
    const RenderedCell cell = render_cell(scene_options, a.frames, a.out);
    const std::string log = run_documented_steps(a.out, a.frames);
    std::cout << log;
    compare_with_truth(a, scene_options, cell, log);
    return 0;
  });
}
