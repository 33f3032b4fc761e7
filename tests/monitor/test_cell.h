// The small cell the run-loop tests share: a 64x48 rectified rig (f 60 px, B 0.1 m), the floor
// 1.5 m under the camera, the hazard 2 m ahead with one stop zone of 1 m, and no fault that the
// test frames would trip by chance (processing up to 1 s allowed, noise frames never frozen).
// Each test sets what it is about on top (restart interlock, hold time, deadlines).
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/io/frame_source.h"
#include "headloc/monitor/config.h"

namespace headloc::testing_cell {

// No time-based fault that a unit test's frames could trip: noise frames never frozen, processing
// up to 10 s, the largest frame deadline and watchdog (5 s).
inline void allow_slow_frames(FaultOptions& f) {
  f.frozen_frames = 0;
  f.max_processing_ms = 1e4;
  f.frame_deadline_ms = 5000;
  f.watchdog_ms = 5000;
}

// A fresh pair of uniform noise (grey levels 30..220) of size, stamped now, named name.
inline StereoFrame noise_pair(cv::RNG& rng, cv::Size size, const std::string& name) {
  cv::Mat image(size, CV_8UC3);
  StereoFrame f;
  rng.fill(image, cv::RNG::UNIFORM, 30, 220);
  f.left = image.clone();
  rng.fill(image, cv::RNG::UNIFORM, 30, 220);
  f.right = image.clone();
  f.t_left_ns = f.t_right_ns = steady_now_ns();
  f.name = name;
  return f;
}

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
