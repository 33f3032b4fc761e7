// Commissioning a cell from headloc-monitor (docs/commissioning.md): the floor fitted to the
// learned background's depth (--learn-background), and the hazard located from an ArUco marker
// at the robot's base (--locate-hazard-marker ID), written into the rig and the config.
#pragma once

#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/head/floor_fit.h"
#include "headloc/io/frame_source.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/foreground.h"

namespace headloc {

struct CommissionOptions {
  // --learn-background: write the floor fitted to the background into the rig even when the rig
  // or the config has one (without it, only a rig with no floor anywhere gets it written).
  bool write_floor = false;
  std::filesystem::path floor_picture;  // the left image with the fitted floor's grid; empty: none
  // --learn-background: the last learned left image beside the learned background disparity in
  // colour (unknown points black); empty: none
  std::filesystem::path background_picture;
  // --learn-background / --print-coverage: the bird's-eye coverage map (coverage.h); empty: none
  std::filesystem::path coverage_picture;
  int locate_hazard_marker = -1;  // marker id, 0..; -1: off
  std::string marker_dictionary = "4x4_50";
  double marker_side_m = 0;    // printed side, metres; 0: unchecked
  int marker_frames = 10;      // frames whose locations are averaged; 1..1000
  double max_spread_m = 0.05;  // the frames' locations agree within this, metres; > 0
  // Throws OptionError naming the option.
  void validate() const;
};

// The floor fit of the background: FloorFitOptions with a commissioning's demands (a larger area,
// a larger share of the view) and the coverage of the view it was fitted on.
FloorFitOptions background_floor_fit_options();

struct BackgroundFloor {
  FloorFit fit;                 // fit.plane empty: refused, fit.refused says why
  int samples = 0;              // background points with a depth
  int floor_samples = 0;        // of them, on the plane (within the fit's tolerance)
  double floor_share = 0;       // floor_samples / samples
  double nearest_floor_m = 0;   // floor seen from this distance from the camera's foot (2nd
  double farthest_floor_m = 0;  // percentile) to this (98th), metres
};

// Fits the floor to the background's depth (the learned disparity upsampled to the rig's size).
BackgroundFloor fit_background_floor(
    const Rig& rig, const BackgroundModel& background,
    const FloorFitOptions& options = background_floor_fit_options());

// The picture of --background-picture: left_rectified (grey or BGR; empty: the map alone) and the
// background's disparity upsampled to the rig's size, colour-mapped from 0 to the largest known
// background disparity (written on it), side by side.
cv::Mat draw_background_picture(const Rig& rig, const BackgroundModel& background,
                                const cv::Mat& left_rectified);

// After --learn-background: fits, reports, and writes the floor into the rig (with rig.yml.bak)
// when the rig and the config have none, or with write_floor; else prints the comparison and the
// config line. Draws the picture when asked (left_rectified: the last learned frame). Returns
// false when the floor was refused; throws Error when write_floor asked for a refused floor.
bool propose_background_floor(const CommissionOptions& options, const MonitorConfig& config,
                              const Rig& rig, const BackgroundModel& background,
                              const cv::Mat& left_rectified, EventLog* events, std::ostream& out);

// The config text with its top-level `hazard:` (flow [x, y, z] or a block list) replaced by
// `hazard: [x, y, z]  # comment`, or that line appended when there is none. Other lines kept.
std::string replace_config_hazard(const std::string& yaml_text, const cv::Vec3d& hazard_left,
                                  const std::string& comment);

// Writes text as the config file: it is parsed as a config first (refused with the parser's
// message: the start-up validation), then check (may throw to refuse); the previous file is kept
// as CONFIG.bak and the write is atomic (temporary file, rename). Returns the config as parsed.
MonitorConfig write_config_text(const std::filesystem::path& config_file, const std::string& text,
                                const std::function<void(const MonitorConfig&)>& check);

// Writes the hazard into the config file (write_config_text, the hazard read back checked).
void write_config_hazard(const std::filesystem::path& config_file, const cv::Vec3d& hazard_left,
                         const std::string& comment);

// --locate-hazard-marker: reads frames, finds the marker in both rectified views, averages the
// located centres over options.marker_frames frames, writes the hazard (above) and logs an event
// "hazard_located". Throws Error with the reason when the marker is not found in any frame or the
// frames disagree by more than max_spread_m.
cv::Vec3d locate_hazard_from_marker(const CommissionOptions& options, const MonitorConfig& config,
                                    const Rig& rig, FrameSource& source, EventLog* events,
                                    std::ostream& out);

}  // namespace headloc
