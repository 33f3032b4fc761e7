// The calibration report (JSON): what was used, what was skipped and why, the errors, the
// parameter uncertainties and the epipolar error after rectification.
//
// {
//   "board": {"cols": 9, "rows": 6, "square_m": 0.025},
//   "image_size": [640, 480],
//   "stereo_rms_px": 0.19, "left_rms_px": ..., "right_rms_px": ...,
//   "initial_rms_px": {"left": ..., "right": ...},        (calibrateCamera, every detected view)
//   "baseline_m": ..., "K1": [9 values], "D1": [...], "K2": ..., "D2": ..., "R": [9], "T": [3],
//   "views": [{"index": 1, "left": "...", "right": "...", "used": true, "rms_px": ...,
//              "left_rms_px": ..., "right_rms_px": ..., "max_px": ..., "mono_rms_px": ...,
//              "reason": ""}],
//   "skipped": [{"index": 10, "left": ..., "right": ..., "reason": "board not found in right"}],
//   "uncertainty": {"left": {"fx":..,"fy":..,"cx":..,"cy":..,"distortion":[5]}, "right": {...},
//                   "rotation_rad": [3], "translation_m": [3], "baseline_m": ...} | null,
//   "rectification": {"method": "fusiello", "epipolar_rms_px": ..., "epipolar_max_px": ...,
//                     "epipolar_mean_px": ..., "points": ...,
//                     "valid_fraction": [left, right]},  (rectified pixels that show the scene)
//   "timing_ms": {"detect": .., "initial": .., "refine": .., "covariance": .., "total": ..},
//   "solver": {"rounds": .., "iterations": ..}
// }
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"
#include "headloc/calib/rectification.h"
#include "headloc/calib/stereo_calibration.h"

namespace headloc {

// A pair where the board was not found in both views.
struct SkippedView {
  long index = 0;
  std::string left, right;  // file names (or capture labels)
  std::string reason;
};

struct ReportView {
  long index = 0;
  std::string left, right;
  bool used = true;
  double rms_px = 0, left_rms_px = 0, right_rms_px = 0, max_px = 0;
  double mono_rms_px = 0;  // per-camera fit of the view (ViewError::mono_rms_px)
  std::string reason;      // why it was dropped; empty when used
};

struct CalibrationReport {
  BoardSpec board;
  cv::Size image_size;
  double stereo_rms_px = 0, left_rms_px = 0, right_rms_px = 0;
  double initial_left_rms_px = 0, initial_right_rms_px = 0;
  double baseline_m = 0;
  cv::Matx33d K1, K2, R;
  std::vector<double> D1, D2;
  cv::Vec3d T;
  std::vector<ReportView> views;
  std::vector<SkippedView> skipped;
  std::optional<StereoUncertainty> uncertainty;
  std::string rectification_method;
  EpipolarError epipolar;
  RectifiedCoverage rectified_valid;
  double detect_ms = 0, initial_ms = 0, refine_ms = 0, covariance_ms = 0, total_ms = 0;
  int rounds = 0, iterations = 0;
};

std::string report_to_json(const CalibrationReport& report);
// Throws FileError (path given) or Error on malformed JSON or missing keys.
CalibrationReport report_from_json(const std::string& text, const std::string& what = "report");

void write_report(const CalibrationReport& report, const std::filesystem::path& path);  // atomic
CalibrationReport read_report(const std::filesystem::path& path);

}  // namespace headloc
