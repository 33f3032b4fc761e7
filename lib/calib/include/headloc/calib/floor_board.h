// The floor measured with the calibration chessboard lying flat on it (docs/commissioning.md):
// the board is found in both rectified views, each corner triangulated with the rig
// (floor_geometry.h), a least-squares plane fitted through the corners, and moved down by the
// board's thickness onto the floor. Its d is the camera's height.
//
// Checks that refuse a wrong measurement rather than write it:
//  - the board in both views (else: which view did not show it);
//  - the corners on the same rows in both rectified views (|v_left - v_right| RMS at most
//    max_row_error_px: a rig that no longer matches the cameras, or the wrong rig file);
//  - the triangulated square side within max_scale_error of the board's (a wrong --square, a
//    wrong board, or a rig whose baseline is off: the height would be off by the same factor);
//  - the corners on one plane (RMS at most max_plane_rms_m: a bent board, a board not lying flat);
//  - the plane below the camera (d > 0 after the thickness) with its normal within max_tilt_deg of
//    the camera's -y axis (a board held up against a wall is not the floor).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"
#include "headloc/calib/live_capture.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/rig.h"

namespace headloc {

struct BoardFloorOptions {
  double board_thickness_m = 0.0;  // the board's top above the floor, metres; 0..0.1
  double max_row_error_px = 1.5;   // RMS |v_left - v_right| of the corners, pixels; > 0
  double max_scale_error = 0.05;   // |measured square / square - 1| at most; (0, 1)
  double max_plane_rms_m = 0.01;   // corners off their plane, metres; > 0
  double max_tilt_deg = 80.0;      // normal from the camera's -y axis, degrees; (0, 90]
  DetectionOptions detection;
  // Throws OptionError naming the field and the value.
  void validate() const;
};

struct BoardFloor {
  bool ok = false;
  std::string refused;           // why not ("" when ok)
  cv::Vec4d floor_plane;         // the floor under the board (valid when ok)
  double camera_height_m = 0;    // floor_plane's d
  double tilt_deg = 0;           // the camera's pitch (normal from -y)
  PlaneFit board_fit;            // the plane through the triangulated corners (the board's top)
  double row_error_rms_px = 0;   // |v_left - v_right| RMS over the corners
  double square_measured_m = 0;  // mean triangulated distance of neighbouring corners
  double board_distance_m = 0;   // distance from the left camera to the board's centre
  bool found_left = false, found_right = false;
  std::vector<cv::Point2f> corners_left, corners_right;  // rectified pixels
  std::vector<cv::Vec3d> corners_3d;                     // left rectified frame, metres
  cv::Mat left_rectified, right_rectified;               // 8-bit BGR
};

// Rectifies the raw pair with the rig (undistort + R1/R2 + P1/P2) for the rig's image size.
void rectify_pair(const Rig& rig, const cv::Mat& left_raw, const cv::Mat& right_raw,
                  cv::Mat& left_rect, cv::Mat& right_rect);

// Measures the floor from one raw pair (8-bit grey or BGR, the rig's size) showing the board
// lying on it. An expected failure (no board, a check above) is a value: ok false, refused says
// why. Throws Error on a pair of the wrong size.
BoardFloor measure_floor_from_board(const Rig& rig, const cv::Mat& left_raw,
                                    const cv::Mat& right_raw, const BoardSpec& board,
                                    const BoardFloorOptions& options = {});

// The left rectified image with the detected corners and the fitted floor's grid (0.5 m cells).
cv::Mat board_floor_picture(const Rig& rig, const BoardFloor& result);

// JSON report of a measurement (floor_plane, camera_height_m, tilt_deg, the checks' figures).
std::string board_floor_report_json(const BoardFloor& result, const BoardSpec& board,
                                    const BoardFloorOptions& options);

// The floor from live cameras (headloc-calibrate --rig RIG --left-device L --right-device R):
// pairs are grabbed and measured until `agreeing` consecutive measurements succeed and agree with
// each other (normals within agree_deg, heights within agree_m: the board lay still and the
// cameras had settled); the last of them is the result. Refused (ok false, refused: the last
// pair's reason, and how many pairs were tried) after max_frames pairs.
struct LiveFloorOptions {
  int skip_frames = 5;     // pairs dropped first (auto exposure settling), >= 0
  int max_frames = 150;    // pairs measured at most, >= 1 (5 s at 30 fps)
  int agreeing = 3;        // consecutive successful measurements that must agree, >= 1
  double agree_deg = 0.5;  // their normals' spread, degrees, (0, 10]
  double agree_m = 0.01;   // their heights' spread, metres, (0, 0.5]
  // Throws OptionError naming the field and the value.
  void validate() const;
};

struct LiveBoardFloor {
  BoardFloor floor;             // the result (or the last refusal)
  cv::Mat left_raw, right_raw;  // the pair it came from (empty when no pair was grabbed)
  int frames = 0;               // pairs measured (after the skipped ones)
};

// Grabs pairs with grab (false: the cameras stopped: Error) and measures each with
// measure_floor_from_board. progress (if set) gets a line now and then.
LiveBoardFloor measure_floor_live(const Rig& rig, const PairGrabber& grab, const BoardSpec& board,
                                  const BoardFloorOptions& options, const LiveFloorOptions& live,
                                  const std::function<void(const std::string&)>& progress = {});

// headloc-calibrate --floor-left L --floor-right R --rig RIG: measure, then write the rig (in
// place with RIG.bak kept, or to out), the report and the picture, each atomically. Throws Error
// with the reason when the measurement is refused (nothing is written then).
struct FloorFromBoardRun {
  std::filesystem::path rig;          // the calibrated rig, required
  std::filesystem::path left, right;  // the pair, required unless grab is set
  std::filesystem::path out;          // rig file to write; empty: rig, in place (backup rig.bak)
  std::filesystem::path report;       // JSON; empty: none
  std::filesystem::path picture;      // PNG; empty: none
  BoardSpec board;
  BoardFloorOptions options;
  // Live instead of left/right: pairs from grab (measure_floor_live); the pair used is saved as
  // save_dir/floor_left.png and floor_right.png when save_dir is set.
  PairGrabber grab;
  LiveFloorOptions live;
  std::filesystem::path save_dir;
  std::function<void(const std::string&)> progress;  // live: a line now and then (if set)
};

BoardFloor run_floor_from_board(const FloorFromBoardRun& run);

}  // namespace headloc
