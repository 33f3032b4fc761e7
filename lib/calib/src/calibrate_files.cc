#include "headloc/calib/calibrate_files.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cassert>
#include <cstdio>

#include "headloc/calib/outputs.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

std::string size_str(cv::Size s) {
  return std::to_string(s.width) + "x" + std::to_string(s.height);
}

void say(const ProgressFn& progress, const std::string& line) {
  if (progress) progress(line);
}

void require_folder(const std::filesystem::path& file, const char* field) {
  if (file.empty()) return;
  const auto parent = file.parent_path();
  require_option(parent.empty() || std::filesystem::is_directory(parent), field, file.string(),
                 "a path in an existing folder (" + parent.string() + " does not exist)");
}

}  // namespace

void CalibrateOptions::validate() const {
  require_option(!left_glob.empty(), "left", "''", "a glob of the left images");
  require_option(!right_glob.empty(), "right", "''", "a glob of the right images");
  require_option(!out.empty(), "out", "''", "the rig file to write");
  board.validate();
  detection.validate();
  calibration.validate();
  require_folder(out, "out");
  require_folder(report, "report");
  require_folder(preview, "preview");
  require_option(ros_dir.empty() || std::filesystem::is_directory(ros_dir), "ros-dir",
                 ros_dir.string(), "an existing folder");
}

DetectedViews detect_views(const std::vector<ImagePair>& pairs, const BoardSpec& board,
                           const DetectionOptions& detection, int min_views,
                           const ProgressFn& progress) {
  Stopwatch watch;
  DetectedViews out;
  int found_left = 0, found_right = 0;
  std::filesystem::path first;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const ImagePair& pair = pairs[i];
    const cv::Mat left = load_image(pair.left, ImageMode::kGray);
    const cv::Mat right = load_image(pair.right, ImageMode::kGray);
    if (out.image_size.empty()) {
      out.image_size = left.size();
      first = pair.left;
    }
    for (const auto& [image, path] : {std::pair{&left, &pair.left}, std::pair{&right, &pair.right}})
      if (image->size() != out.image_size)
        throw Error("image sizes differ: " + path->string() + " is " + size_str(image->size()) +
                    ", " + first.string() + " is " + size_str(out.image_size) +
                    ": all images of a calibration must have one size");
    const auto l = detect_board(left, board, detection);
    const auto r = detect_board(right, board, detection);
    found_left += l.has_value();
    found_right += r.has_value();
    std::string status;
    if (l && r) {
      out.views.push_back({pair.index, l->corners, r->corners});
      out.pairs.push_back(pair);
      status = "board found (sub-pixel windows " + std::to_string(2 * l->half_window_px + 1) +
               " and " + std::to_string(2 * r->half_window_px + 1) + " px)";
    } else {
      status = !l && !r ? "board not found in either image"
               : !l     ? "board not found in the left image"
                        : "board not found in the right image";
      out.skipped.push_back({pair.index, pair.left.string(), pair.right.string(), status});
      status += ": skipped";
    }
    say(progress, "detect " + std::to_string(i + 1) + "/" + std::to_string(pairs.size()) + ": " +
                      pair.left.filename().string() + " + " + pair.right.filename().string() +
                      ": " + status);
  }
  out.detect_ms = watch.elapsed_ms();
  if (static_cast<int>(out.views.size()) < min_views) {
    const std::string board_str = std::to_string(board.cols) + "x" + std::to_string(board.rows);
    std::string msg = "the " + board_str + " board was found in both images of " +
                      std::to_string(out.views.size()) + " of " + std::to_string(pairs.size()) +
                      " pairs (left " + std::to_string(found_left) + ", right " +
                      std::to_string(found_right) + "); at least " + std::to_string(min_views) +
                      " are needed";
    if (found_left + found_right == 0)
      msg += ": check --board (COLSxROWS counts inner corners, 9x6 for a board of 10x7 squares)";
    throw Error(msg);
  }
  return out;
}

CalibrateOutcome calibrate_views(const DetectedViews& detected, const BoardSpec& board,
                                 const StereoCalibrationOptions& calibration,
                                 RectificationMethod rectification, const ProgressFn& progress) {
  Stopwatch watch;
  CalibrateOutcome out;
  say(progress, "calibrate: " + std::to_string(detected.views.size()) + " views, " +
                    std::to_string(board.corner_count()) + " corners each");
  out.calibration =
      calibrate_stereo(detected.views, board, detected.image_size, calibration, progress);
  const StereoCalibrationResult& c = out.calibration;
  say(progress, "calibrate: stereo rms " + fixed(c.rms_px, 4) + " px over " +
                    std::to_string(c.used_view_count()) + " views after " +
                    std::to_string(c.rounds) + " round(s), " + std::to_string(c.iterations) +
                    " iterations");
  // Disparity is left x minus right x: the right camera must sit at +x of the left one.
  const cv::Vec3d right_centre = -(c.R.t() * c.T);
  if (right_centre[0] <= 0)
    throw Error("the right camera's centre is at x = " + fixed(right_centre[0], 4) +
                " m in the left camera's frame, left of the left camera: the left and right "
                "images are swapped (swap --left and --right, or the devices)");
  out.rig = make_rig(c, rectification);
  std::vector<StereoView> used;
  for (size_t i = 0; i < detected.views.size(); ++i)
    if (c.views[i].used) used.push_back(detected.views[i]);
  out.epipolar = epipolar_error(out.rig, used);
  say(progress, "rectify (" + to_string(rectification) + "): epipolar rms " +
                    fixed(out.epipolar.rms_px, 4) + " px, max " + fixed(out.epipolar.max_px, 4) +
                    " px");

  CalibrationReport& r = out.report;
  r.board = board;
  r.image_size = detected.image_size;
  r.stereo_rms_px = c.rms_px;
  r.left_rms_px = c.left_rms_px;
  r.right_rms_px = c.right_rms_px;
  r.initial_left_rms_px = c.initial_left_rms_px;
  r.initial_right_rms_px = c.initial_right_rms_px;
  r.baseline_m = cv::norm(c.T);
  r.K1 = c.K1;
  r.K2 = c.K2;
  r.R = c.R;
  r.T = c.T;
  r.D1.assign(c.D1.ptr<double>(), c.D1.ptr<double>() + c.D1.total());
  r.D2.assign(c.D2.ptr<double>(), c.D2.ptr<double>() + c.D2.total());
  for (size_t i = 0; i < c.views.size(); ++i) {
    const ViewError& e = c.views[i];
    const ImagePair& p = detected.pairs[i];
    r.views.push_back({e.index, p.left.string(), p.right.string(), e.used, e.rms_px, e.left_rms_px,
                       e.right_rms_px, e.max_px, e.mono_rms_px, e.reason});
  }
  r.skipped = detected.skipped;
  r.uncertainty = c.uncertainty;
  r.rectification_method = to_string(rectification);
  r.epipolar = out.epipolar;
  r.rectified_valid = rectified_coverage(out.rig);
  r.detect_ms = detected.detect_ms;
  r.initial_ms = c.initial_ms;
  r.refine_ms = c.refine_ms;
  r.covariance_ms = c.covariance_ms;
  r.rounds = c.rounds;
  r.iterations = c.iterations;
  out.total_ms = watch.elapsed_ms() + detected.detect_ms;
  r.total_ms = out.total_ms;
  return out;
}

void write_outputs(const CalibrateOutcome& outcome, const DetectedViews& detected,
                   const CalibrateOptions& options) {
  // Build every output in memory first; then write each atomically.
  cv::Mat preview;
  if (!options.preview.empty()) {
    std::vector<size_t> used;
    for (size_t i = 0; i < outcome.calibration.views.size(); ++i)
      if (outcome.calibration.views[i].used) used.push_back(i);
    assert(!used.empty());
    std::sort(used.begin(), used.end(), [&](size_t a, size_t b) {
      return outcome.calibration.views[a].rms_px < outcome.calibration.views[b].rms_px;
    });
    const size_t v = used[used.size() / 2];
    const ImagePair& pair = detected.pairs[v];
    const bool in_memory = v < detected.left_images.size() && v < detected.right_images.size();
    preview = make_rectified_preview(
        outcome.rig, in_memory ? detected.left_images[v] : load_image(pair.left, ImageMode::kColor),
        in_memory ? detected.right_images[v] : load_image(pair.right, ImageMode::kColor),
        detected.views[v].left, detected.views[v].right);
  }
  write_rig(outcome.rig, options.out);
  if (!options.report.empty()) write_report(outcome.report, options.report);
  if (!preview.empty()) save_image(options.preview, preview);
  if (!options.ros_dir.empty()) write_ros_camera_info(outcome.rig, options.ros_dir);
}

CalibrateOutcome run_calibrate(const CalibrateOptions& options, const ProgressFn& progress) {
  options.validate();
  const auto left = expand_glob(options.left_glob, "--left");
  const auto right = expand_glob(options.right_glob, "--right");
  const auto pairs = match_pairs(left, right);
  say(progress, "pairs: " + std::to_string(pairs.size()) + " matched by file number");
  const DetectedViews detected = detect_views(pairs, options.board, options.detection,
                                              options.calibration.min_views, progress);
  CalibrateOutcome outcome = calibrate_views(detected, options.board, options.calibration,
                                             options.rectification, progress);
  write_outputs(outcome, detected, options);
  return outcome;
}

}  // namespace headloc
