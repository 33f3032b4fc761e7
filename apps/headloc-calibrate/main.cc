// headloc-calibrate: stereo rig calibration from chessboard image pairs or two live cameras.
//   headloc-calibrate --left 'GLOB' --right 'GLOB' --board COLSxROWS --square METRES --out RIG
//                     [--report REPORT.json] [--preview PREVIEW.png] [--ros-dir DIR]
//   headloc-calibrate --left-device /dev/videoN --right-device /dev/videoM --board ... --out RIG
//   headloc-calibrate --rig RIG --floor-left L --floor-right R --board COLSxROWS --square METRES
//                     [--board-thickness M] [--out RIG2] [--report F.json] [--preview P.png]
//   headloc-calibrate --rig RIG --left-device /dev/videoN --right-device /dev/videoM --board ...
//                     [--floor-frames N] [--save-dir DIR]     (the floor from the live cameras)
//   headloc-calibrate --marker-picture P.png --marker-id ID [--marker-dictionary 4x4_50]
#include <cstdio>
#include <exception>
#include <iostream>
#include <sstream>

#include "common/cli.h"
#include "headloc/calib/calibrate_files.h"
#include "headloc/calib/floor_board.h"
#include "headloc/calib/marker.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "live.h"

namespace {

using namespace headloc;
namespace po = boost::program_options;

constexpr const char* kUsage =
    "headloc-calibrate --left 'GLOB' --right 'GLOB' --board COLSxROWS --square METRES --out RIG "
    "[--report REPORT.json] [--preview PREVIEW.png] [--ros-dir DIR]\n"
    "       headloc-calibrate --left-device /dev/videoN --right-device /dev/videoM --board "
    "COLSxROWS --square METRES --out RIG [...]\n"
    "       headloc-calibrate --rig RIG --floor-left L --floor-right R --board COLSxROWS --square "
    "METRES [--board-thickness M] [--out RIG2] [--report F.json] [--preview P.png]\n"
    "       headloc-calibrate --rig RIG --left-device /dev/videoN --right-device /dev/videoM "
    "--board COLSxROWS --square METRES [--floor-frames N] [--save-dir DIR] [...]\n"
    "       headloc-calibrate --marker-picture P.png --marker-id ID [--marker-dictionary 4x4_50] "
    "[--marker-px 800]";

void apply_fixed_terms(const std::string& list, StereoCalibrationOptions& o) {
  std::stringstream ss(list);
  std::string term;
  while (std::getline(ss, term, ',')) {
    if (term == "k1")
      o.free_k1 = false;
    else if (term == "k2")
      o.free_k2 = false;
    else if (term == "p1")
      o.free_p1 = false;
    else if (term == "p2")
      o.free_p2 = false;
    else if (term == "k3")
      o.free_k3 = false;
    else if (!term.empty())
      throw OptionError("fix-distortion = " + list + ": expected a comma list of k1 k2 p1 p2 k3");
  }
}

void print_summary(const CalibrateOutcome& outcome) {
  const auto& r = outcome.report;
  std::printf("stereo rms %.4f px (left %.4f, right %.4f) over %d of %zu views\n", r.stereo_rms_px,
              r.left_rms_px, r.right_rms_px, outcome.calibration.used_view_count(),
              r.views.size() + r.skipped.size());
  std::printf("baseline %.5f m, epipolar error after rectification (%s) rms %.4f px, max %.4f px\n",
              r.baseline_m, r.rectification_method.c_str(), r.epipolar.rms_px, r.epipolar.max_px);
  // mono_px: the view's fit with each camera alone (its own board pose per camera).
  std::printf("%-6s %-10s %-10s %-10s %-10s %s\n", "view", "rms_px", "left_px", "right_px",
              "mono_px", "status");
  for (const auto& v : r.views)
    std::printf("%-6ld %-10.4f %-10.4f %-10.4f %-10.4f %s\n", v.index, v.rms_px, v.left_rms_px,
                v.right_rms_px, v.mono_rms_px, v.used ? "used" : ("dropped: " + v.reason).c_str());
  for (const auto& s : r.skipped)
    std::printf("%-6ld %-43s skipped: %s\n", s.index, "", s.reason.c_str());
}

// --floor-left/--floor-right: the floor from the board lying on it, written into the rig.
int run_floor(FloorFromBoardRun& f, const std::string& report, const std::string& preview,
              bool quiet) {
  f.report = report;
  f.picture = preview;
  const BoardFloor r = run_floor_from_board(f);
  const auto& p = r.floor_plane;
  std::printf("floor_plane [%.6f, %.6f, %.6f, %.4f]\ncamera_height %.4f m, pitch %.2f deg\n", p[0],
              p[1], p[2], p[3], r.camera_height_m, r.tilt_deg);
  std::printf(
      "board %dx%d at %.2f m: corners off plane rms %.1f mm (max %.1f), row error rms %.2f px, "
      "square %.1f mm (board %.1f mm)\n",
      f.board.cols, f.board.rows, r.board_distance_m, r.board_fit.rms_m * 1000,
      r.board_fit.max_m * 1000, r.row_error_rms_px, r.square_measured_m * 1000,
      f.board.square_m * 1000);
  if (!quiet)
    std::fprintf(stderr, "headloc-calibrate: wrote floor_plane and camera_height into %s%s\n",
                 (f.out.empty() ? f.rig : f.out).string().c_str(),
                 f.out.empty() ? " (the previous file kept as .bak)" : "");
  return 0;
}

// Everything the command line sets.
struct Args {
  CalibrateOptions o;
  FloorFromBoardRun floor;
  std::string marker_picture, marker_dictionary = "4x4_50";
  int marker_id = -1, marker_px = 800;
  app::LiveOptions live;
  std::string board_file;
  int half_window = 0;
  std::string board, fixed, rectification = "fusiello", out, report, preview, ros_dir, save_dir;
  double square = 0;
  bool keep_outliers = false, quiet = false, headless = false;
};

po::options_description describe_options(Args& a) {
  CalibrateOptions& o = a.o;
  FloorFromBoardRun& floor = a.floor;
  app::LiveOptions& live = a.live;
  po::options_description desc("options");
  desc.add_options()("help,h", "show this help")("left", po::value(&o.left_glob),
                                                 "glob of the left images (quote it)")(
      "right", po::value(&o.right_glob), "glob of the right images; pairs match by file number")(
      "board", po::value(&a.board), "chessboard inner corners COLSxROWS, e.g. 9x6")(
      "board-file", po::value(&a.board_file),
      "board definition file (calib/boards/), instead of --board and --square")(
      "square", po::value(&a.square), "chessboard square side, metres")(
      "out", po::value(&a.out), "rig file to write (OpenCV YAML); required but with --floor-left")(
      "rig", po::value(&floor.rig),
      "floor mode: the calibrated rig to add the floor to (in place, RIG.bak kept, unless --out)")(
      "floor-left", po::value(&floor.left),
      "floor mode: left image of the chessboard lying flat on the floor")(
      "floor-right", po::value(&floor.right), "floor mode: right image of the same moment")(
      "board-thickness", app::value_with_default(&floor.options.board_thickness_m),
      "floor mode: the board's thickness, metres (its top above the floor)")(
      "floor-frames", po::value(&floor.live.max_frames)->default_value(floor.live.max_frames),
      "floor mode with --left-device/--right-device: pairs to try before refusing (the first "
      "3 consecutive ones that measure the same floor are taken)")(
      "marker-picture", po::value(&a.marker_picture),
      "write a printable ArUco marker (for headloc-monitor --locate-hazard-marker) and exit")(
      "marker-id", po::value(&a.marker_id), "the marker's id in its dictionary")(
      "marker-dictionary", po::value(&a.marker_dictionary)->default_value(a.marker_dictionary),
      "4x4_50, 4x4_100, ..., 7x7_1000, original")(
      "marker-px", po::value(&a.marker_px)->default_value(a.marker_px),
      "the marker's side in the picture, pixels (a white margin of 1/8 of it is added)")(
      "report", po::value(&a.report), "report JSON to write")(
      "preview", po::value(&a.preview), "rectified side-by-side PNG to write")(
      "ros-dir", po::value(&a.ros_dir), "folder for ROS camera_info left.yaml and right.yaml")(
      "rectification", po::value(&a.rectification)->default_value(a.rectification),
      "fusiello | opencv")("fix-distortion", po::value(&a.fixed),
                           "distortion terms held at 0, e.g. k3 or p1,p2,k3")(
      "fix-principal-point", po::bool_switch(&o.calibration.fix_principal_point),
      "hold cx, cy at the image centre")("keep-outliers", po::bool_switch(&a.keep_outliers),
                                         "do not drop outlier views")(
      "outlier-factor",
      po::value(&o.calibration.outlier_factor)->default_value(o.calibration.outlier_factor),
      "drop views whose rms exceeds this multiple of the median view rms")(
      "outlier-min-px", app::value_with_default(&o.calibration.outlier_min_px),
      "never drop views under this rms, px")(
      "robust-loss-px",
      po::value(&o.calibration.robust_loss_px)->default_value(o.calibration.robust_loss_px),
      "Huber scale per corner, px (0: least squares)")(
      "window-fraction", app::value_with_default(&o.detection.window_fraction),
      "sub-pixel half-window as a fraction of the smallest corner spacing")(
      "half-window", po::value(&a.half_window),
      "fixed sub-pixel half-window w, px (window 2w+1; cornerSubPix winSize w), instead of the "
      "adaptive one")("threads", po::value(&o.calibration.num_threads)->default_value(1),
                      "solver threads")("left-device", po::value(&live.left_device),
                                        "live mode: left V4L2 camera /dev/videoN")(
      "right-device", po::value(&live.right_device), "live mode: right V4L2 camera")(
      "views", po::value(&live.capture.target_views)->default_value(live.capture.target_views),
      "live mode: views to capture before calibrating")(
      "save-dir", po::value(&a.save_dir),
      "live mode: save the captured pairs in this folder (floor mode: the pair used, "
      "floor_left.png and floor_right.png)")("headless", po::bool_switch(&a.headless),
                                             "live mode: no window")(
      "quiet,q", po::bool_switch(&a.quiet), "no progress on stderr");
  return desc;
}

// --marker-picture: a printable ArUco marker.
int write_marker_picture(const Args& a) {
  if (a.marker_id < 0) throw OptionError("--marker-id ID is required with --marker-picture");
  save_image(a.marker_picture,
             draw_marker_picture(a.marker_dictionary, a.marker_id, a.marker_px, a.marker_px / 8));
  std::printf(
      "wrote ArUco marker %d (%s) to %s: print it, measure its black square's side "
      "for --marker-size\n",
      a.marker_id, a.marker_dictionary.c_str(), a.marker_picture.c_str());
  return 0;
}

BoardSpec board_from_args(const Args& a, const po::variables_map& vm) {
  if (!a.board_file.empty()) {
    if (vm.count("board") || vm.count("square"))
      throw OptionError("give either --board-file or --board and --square, not both");
    return read_board(a.board_file);
  }
  if (!vm.count("board")) throw OptionError("--board COLSxROWS is required (or --board-file)");
  if (!vm.count("square")) throw OptionError("--square METRES is required (or --board-file)");
  return parse_board(a.board, a.square);
}

// --rig with --floor-left/--floor-right: the floor from one pair of the board lying on it.
// With --left-device/--right-device instead of the pair: from the live cameras.
int run_floor_mode(Args& a, const po::variables_map& vm) {
  if (vm.count("left") || vm.count("right"))
    throw OptionError(
        "floor mode (--rig, --floor-left, --floor-right) takes no --left/--right globs: one pair "
        "of the board lying on the floor, or --left-device/--right-device");
  FloorFromBoardRun& floor = a.floor;
  const bool live = vm.count("left-device") || vm.count("right-device");
  if (floor.rig.empty()) throw OptionError("--rig RIG is required with --floor-left");
  if (live && (vm.count("floor-left") || vm.count("floor-right")))
    throw OptionError("give either --floor-left/--floor-right or --left-device/--right-device");
  if (!live && (floor.left.empty() || floor.right.empty()))
    throw OptionError(
        "--floor-left and --floor-right are both required with --rig (or --left-device and "
        "--right-device for the live cameras)");
  if (live) {
    if (!a.save_dir.empty() && !std::filesystem::is_directory(a.save_dir))
      throw OptionError("save-dir = " + a.save_dir + ": expected an existing folder");
    floor.live.validate();
    floor.save_dir = a.save_dir;
    floor.grab = app::open_live_pair(a.live.left_device, a.live.right_device);
    if (!a.quiet)
      floor.progress = [](const std::string& line) {
        std::cerr << "headloc-calibrate: " << line << "\n";
      };
  }
  floor.board = a.o.board;
  floor.out = a.out;
  floor.options.detection = a.o.detection;
  if (vm.count("half-window"))
    floor.options.detection.min_half_window_px = floor.options.detection.max_half_window_px =
        a.half_window;
  return run_floor(floor, a.report, a.preview, a.quiet);
}

// The stereo calibration, from image globs or live cameras.
int run_calibration(Args& a, const po::variables_map& vm) {
  CalibrateOptions& o = a.o;
  if (a.out.empty()) throw OptionError("--out RIG is required");
  o.out = a.out;
  o.report = a.report;
  o.preview = a.preview;
  o.ros_dir = a.ros_dir;
  if (vm.count("half-window")) {
    require_option(a.half_window >= 1, "half-window", std::to_string(a.half_window), ">= 1 pixel");
    o.detection.min_half_window_px = o.detection.max_half_window_px = a.half_window;
  }
  o.rectification = parse_rectification_method(a.rectification);
  apply_fixed_terms(a.fixed, o.calibration);
  o.calibration.drop_outliers = !a.keep_outliers;
  const ProgressFn progress = [quiet = a.quiet](const std::string& line) {
    if (!quiet) std::cerr << "headloc-calibrate: " << line << "\n";
  };
  const bool live_mode = vm.count("left-device") || vm.count("right-device");
  if (live_mode) {
    if (vm.count("left") || vm.count("right"))
      throw OptionError("give either --left/--right image globs or --left-device/--right-device");
    o.left_glob = o.right_glob = "live";
    a.live.calibrate = o;
    a.live.save_dir = a.save_dir;
    a.live.show = !a.headless;
    if (!a.save_dir.empty() && !std::filesystem::is_directory(a.save_dir))
      throw OptionError("save-dir = " + a.save_dir + ": expected an existing folder");
    return app::run_live(a.live, progress);
  }
  if (!vm.count("left") || !vm.count("right"))
    throw OptionError("--left and --right image globs are required (or live mode devices)");
  const CalibrateOutcome outcome = run_calibrate(o, progress);
  print_summary(outcome);
  return 0;
}

int run(int argc, char** argv) {
  Args a;
  po::options_description desc = describe_options(a);
  po::variables_map vm;
  app::Program program;
  program.name = "headloc-calibrate";
  program.usage = kUsage;
  program.exit_statuses[1].meaning =
      "bad option, image or board, too few usable views, or live mode quit: no rig written";
  if (!app::parse_command_line(argc, argv, desc, vm, program)) return 0;
  if (vm.count("marker-picture")) return write_marker_picture(a);
  a.o.board = board_from_args(a, vm);
  const bool floor_mode = vm.count("floor-left") || vm.count("floor-right") || vm.count("rig");
  return floor_mode ? run_floor_mode(a, vm) : run_calibration(a, vm);
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main("headloc-calibrate", [&] { return run(argc, argv); });
}
