// The small cell the run-loop tests share: a 64x48 rectified rig (f 60 px, B 0.1 m), the floor
// 1.5 m under the camera, the hazard 2 m ahead with one stop zone of 1 m, and no fault that the
// test frames would trip by chance (processing up to 1 s allowed, noise frames never frozen).
// Each test sets what it is about on top (restart interlock, hold time, deadlines).
#pragma once

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"

namespace headloc::testing_cell {

inline MonitorConfig one_zone_config() {
  MonitorConfig c;
  c.hazard_left = {0, 0, 2};
  c.floor_plane = cv::Vec4d(0, -1, 0, 1.5);
  c.zones = {{"danger", ZoneKind::kStop, 1.0}};
  c.faults.max_processing_ms = 1000;
  c.faults.frozen_frames = 0;
  return c;
}

inline Rig test_rig() { return make_rectified_rig({64, 48}, 60, {32, 24}, 0.1); }

}  // namespace headloc::testing_cell
