// Live calibration from two V4L2 cameras (headloc-calibrate --left-device --right-device).
#pragma once

#include <string>

#include "headloc/calib/calibrate_files.h"
#include "headloc/calib/capture.h"
#include "headloc/calib/live_capture.h"

namespace headloc::app {

struct LiveOptions {
  std::string left_device, right_device;  // /dev/videoN paths
  CalibrateOptions calibrate;             // board, outputs, detection and solver options
  CaptureOptions capture;
  std::filesystem::path save_dir;  // captured pairs are saved here when set
  bool show = true;                // open a window (off: headless, no key control)
};

// Opens both cameras (throws Error with a clear message when a device is missing or cannot be
// opened), captures views until enough are in (or 'c' is pressed), calibrates and writes the
// outputs (the preview from the captured images). 'space' captures now, 'q' or Esc quits without
// calibrating (returns 1). The capture loop is capture_live_views (headloc/calib/live_capture.h).
int run_live(const LiveOptions& options, const ProgressFn& progress);

// Opens both cameras (the same checks and messages as run_live) and returns a grabber of their
// pairs (both grabbed before either is retrieved); the cameras close with the last copy of it.
PairGrabber open_live_pair(const std::string& left_device, const std::string& right_device);

}  // namespace headloc::app
