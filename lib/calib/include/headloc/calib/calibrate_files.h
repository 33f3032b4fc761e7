// The whole headloc-calibrate run on image files: match pairs, detect the board in both views,
// calibrate, rectify, and write the rig, the report, the preview and ROS camera_info files.
// Everything is computed before anything is written, and every file is written atomically, so a
// failed run leaves no half-written output.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"
#include "headloc/calib/image_pairs.h"
#include "headloc/calib/rectification.h"
#include "headloc/calib/report.h"
#include "headloc/calib/stereo_calibration.h"
#include "headloc/core/rig.h"

namespace headloc {

struct CalibrateOptions {
  std::string left_glob, right_glob;  // shell globs of the left and right images
  BoardSpec board;
  std::filesystem::path out;      // rig file (required)
  std::filesystem::path report;   // report JSON; empty: none
  std::filesystem::path preview;  // rectified side-by-side PNG; empty: none
  std::filesystem::path ros_dir;  // folder for left.yaml / right.yaml; empty: none
  DetectionOptions detection;
  StereoCalibrationOptions calibration;
  RectificationMethod rectification = RectificationMethod::kFusiello;
  // Throws OptionError naming the field: globs and out given, output folders exist.
  void validate() const;
};

// Boards found in both views of the pairs; the rest are skipped with a reason.
struct DetectedViews {
  std::vector<StereoView> views;
  std::vector<ImagePair> pairs;  // the pair of each view (same order)
  std::vector<SkippedView> skipped;
  cv::Size image_size;
  double detect_ms = 0;
  // Live mode keeps the captured images (same order as views); file mode reloads from pairs.
  std::vector<cv::Mat> left_images, right_images;
};

// Loads every pair and detects the board. Throws Error when an image cannot be read, image sizes
// differ, or fewer than min_views pairs show the board in both views (the message says how many
// left and right images showed it, which points at a wrong --board).
DetectedViews detect_views(const std::vector<ImagePair>& pairs, const BoardSpec& board,
                           const DetectionOptions& detection, int min_views,
                           const ProgressFn& progress = {});

struct CalibrateOutcome {
  Rig rig;
  StereoCalibrationResult calibration;
  EpipolarError epipolar;  // of the used views, after rectification with rig
  CalibrationReport report;
  double total_ms = 0;
};

// Calibrates from views and builds the rig and report (writes nothing).
CalibrateOutcome calibrate_views(const DetectedViews& detected, const BoardSpec& board,
                                 const StereoCalibrationOptions& calibration,
                                 RectificationMethod rectification,
                                 const ProgressFn& progress = {});

// Writes the rig, and the report, preview and ROS files the options ask for. The preview shows
// the used view with the median error.
void write_outputs(const CalibrateOutcome& outcome, const DetectedViews& detected,
                   const CalibrateOptions& options);

// The whole run.
CalibrateOutcome run_calibrate(const CalibrateOptions& options, const ProgressFn& progress = {});

}  // namespace headloc
