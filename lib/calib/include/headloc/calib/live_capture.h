// Live capture of calibration views from any source of image pairs (two V4L2 cameras in
// headloc-calibrate, recorded frames in tests): detect the board in every pair, keep a pair when
// the board is held still in a new pose (CaptureSession), until enough views are in.
#pragma once

#include <functional>
#include <optional>

#include <opencv2/core.hpp>

#include "headloc/calib/board.h"
#include "headloc/calib/calibrate_files.h"
#include "headloc/calib/capture.h"

namespace headloc {

// Delivers the next image pair; false when the source has no more frames (or failed).
using PairGrabber = std::function<bool(cv::Mat& left, cv::Mat& right)>;

enum class LiveCommand { kNone, kCapture, kCalibrate, kQuit };

// What the display sees of each frame pair, after the capture decision.
struct LiveFrame {
  const cv::Mat& left;
  const cv::Mat& right;
  const std::optional<BoardDetection>& left_board;
  const std::optional<BoardDetection>& right_board;
  const CaptureSession& session;
  CaptureEvent event;
};
// Shows a frame and returns the user's command (applied to the next frame pair).
using LiveDisplay = std::function<LiveCommand(const LiveFrame& frame)>;

struct LiveCaptureOptions {
  BoardSpec board;
  DetectionOptions detection;
  CaptureOptions capture;  // capture.target_views ends the capture
  int min_views = 3;       // views needed to calibrate (kCalibrate, end of source), >= 3
  void validate() const;
};

struct LiveCaptureResult {
  DetectedViews detected;  // captured views, their images, labels "live-left-N"
  bool quit = false;       // the user quit: do not calibrate
  int frames = 0;          // frame pairs processed
  double capture_ms = 0;
};

// Runs until target_views are captured, the display answers kCalibrate (with min_views in) or
// kQuit, or the source ends. Throws Error when the source ends with fewer than min_views views, or
// when a frame pair's images differ in size from the first.
LiveCaptureResult capture_live_views(const PairGrabber& grab, const LiveCaptureOptions& options,
                                     const LiveDisplay& display = {},
                                     const ProgressFn& progress = {});

}  // namespace headloc
