// The monitor's configuration file: plain YAML written by people (DESIGN.md, docs/monitor.md).
//
//   rig: rig.yml                    # paths are relative to this file
//   skin_model: skin.yml
//   background: background.yml      # written by --learn-background
//   hazard: [0.0, 1.66, 1.65]       # metres, left rectified camera frame
//   floor_plane: [0, -1, 0, 1.9]    # optional: overrides the rig's floor_plane
//   zones:
//     - {name: approach, kind: warning, distance_m: 2.6}
//     - {name: near, kind: slow, distance_m: 1.8}
//     - {name: danger, kind: stop, distance_m: 1.0}
//     # or a box in the hazard's floor frame (zones.h): {name: danger, kind: stop,
//     #                                                  box: {x: [-0.8, 0.8], y: [-0.5, 0.9]}}
//   machine_volumes:                # optional: the machine's own moving parts (machine_volumes.h)
//     - {name: arm, box: {x: [-0.85, 0.85], y: [-0.05, 0.65]}, height_m: [0, 1.45]}
//   hold_time_s: 1.0
//   restart_interlock: true
//   allow_short_stop_zone: false    # true: a stop zone shorter than ISO 13855's S only warns
//   coverage: {max_uncovered_stop_share: 0.05, warn_only: false}   # coverage.h
//   faults: {frame_deadline_ms: 250, ...}     # FaultOptions
//   tracking: {gate_m: 0.6, ...}              # TrackerOptions + RoiOptions
//   presence: {min_volume_m3: 0.06, ...}      # PresenceOptions
//   iso13855: {machine_stop_time_ms: 300, monitor_response_time_ms: 120, intrusion_distance_mm:
//   850}
//   separation: {robot_max_speed_mps: 1.5, ...}   # SeparationOptions (separation.h); absent: off
//   attention: {pose_model: pose.yml.gz, facing_limit_deg: 30, ...}  # attention.h; absent: off
//   outputs:
//     mqtt: {host: 127.0.0.1, port: 1883, topic_prefix: headloc/cell1, qos: 1}
//     modbus: {bind_address: 127.0.0.1, port: 1502}
//
// Every key is checked: an unknown key, a key given twice in one map, a value of the wrong type or
// out of range throws FileError naming the file, the key and the value (and the line). Numbers are
// decimal: a leading zero ("01502", which YAML 1.1 reads as octal) is refused.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/attention.h"
#include "headloc/monitor/coverage.h"
#include "headloc/monitor/faults.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/machine_volumes.h"
#include "headloc/monitor/output_options.h"
#include "headloc/monitor/separation.h"
#include "headloc/monitor/state_machine.h"
#include "headloc/monitor/zones.h"
#include "headloc/track/kalman_tracker.h"
#include "headloc/track/roi.h"

namespace headloc {

// ISO 13855 minimum distance inputs (see iso13855.h).
struct Iso13855Options {
  double machine_stop_time_ms = 300;  // robot stopping time after the stop signal, ms, >= 0
  double monitor_response_time_ms =
      120;                             // detection to output, ms, > 0 (measure it: docs/monitor.md)
  double intrusion_distance_mm = 850;  // C: reach towards the hazard before detection, mm, >= 0
  void validate() const;
};

// Head-search settings a cell may change (docs/head.md, step 9); unset = headloc's default.
struct HeadSettings {
  std::optional<double> score_threshold;        // s a candidate needs, -1..1 (0.48)
  std::optional<double> min_below_fill;         // body test, 0..1 (0.4; 0 = off)
  std::optional<double> max_level_share;        // level-surface test, 0..1 (0.012; 1 = off)
  std::optional<double> centre_front_window_m;  // head centre from the front surface, 0..2 m
                                                // (the workcell preset's 0.15; 0 = whole slice)
  void validate() const;
};

struct MonitorConfig {
  std::filesystem::path file;  // the config file itself (paths below are resolved against it)
  std::filesystem::path rig;   // absolute or relative to the working directory after loading
  std::filesystem::path skin_model;
  std::filesystem::path background;
  cv::Vec3d hazard_left{0, 0, 0};        // metres, left rectified frame
  std::optional<cv::Vec4d> floor_plane;  // overrides the rig's
  std::vector<Zone> zones;
  // Cut-outs for the machine's own moving parts (machine_volumes.h); empty = none. Non-empty needs
  // state_machine.restart_interlock.
  std::vector<MachineVolume> machine_volumes;
  // Every person (a head track or a person-sized foreground volume) is taken to reach this much
  // nearer to every zone than measured, metres, [0, 2]: what the measurement leaves out, a foot
  // below presence.min_height_m stepping ahead of a body turned away, a hand, the edge of a carried
  // box (docs/safety.md, "Sequences"). 0 = the measured point alone.
  double person_margin_m = 0.3;
  StateMachineOptions state_machine;
  FaultOptions faults;
  TrackerOptions tracking;
  RoiOptions roi;
  PresenceOptions presence;
  Iso13855Options iso13855;
  HeadSettings heads;
  // A stop zone shorter than the ISO 13855 minimum distance S is refused at start-up; true runs
  // it anyway with a warning on stdout and an event in the event log (iso13855.h). Never for a
  // config without a stop zone.
  bool allow_short_stop_zone = false;
  // What the cameras see of the stop zones (coverage.h), checked at start-up.
  CoverageCheckOptions coverage;
  // Dynamic separation (ISO/TS 15066, separation.h): absent = off (the fixed zones alone). When
  // on, its STOP/SLOW demand joins the zones' (the stricter wins); it never relaxes them.
  std::optional<SeparationOptions> separation;
  // Attention (attention.h): absent = off. When on, the program estimates each head's pose with
  // attention->pose_model, the tracker smooths it and each person's attention is reported; its
  // zone rule (off unless stricter_within_m > 0) may only make the demand stricter.
  std::optional<AttentionOptions> attention;
  std::optional<MqttOptions> mqtt;      // absent section = MQTT off
  std::optional<ModbusOptions> modbus;  // absent section = Modbus off

  // Throws Error naming the field and value (zones via validate_zones, every options struct).
  void validate() const;
};

// Reads, resolves paths and validates. Throws FileError("<file>: <key> = <value>: expected ...").
MonitorConfig read_monitor_config(const std::filesystem::path& path);
// Same from text (file names messages and resolves paths).
MonitorConfig parse_monitor_config(const std::string& yaml_text, const std::filesystem::path& file);

// One key of the file, from the parser's own table (so the list cannot drift from what is read):
// docs/monitor.md carries monitor_config_keys_markdown(), and a test compares the two.
struct MonitorConfigKey {
  std::string key;            // dotted: "faults.frame_deadline_ms"; a section is a key too
  std::string type;           // number, integer, true/false, text, file, [x, y, z], list, section
  std::string range;          // the values validate() accepts ("" = any value of the type)
  std::string default_value;  // as written in the file ("none": unset)
  std::string doc;            // what it means
  bool required = false;      // within its section
};
std::vector<MonitorConfigKey> monitor_config_keys();
// The keys as the Markdown table of docs/monitor.md ("Configuration"), one row per key.
std::string monitor_config_keys_markdown();

// Throws OptionError("<field> = [nx, ny, nz, d]: ...") unless |n| = 1 and d > 0: the plane
// n.x + d = 0 (left rectified frame, the camera at the origin) must have its normal pointing up,
// towards the camera, so that d is the camera's height above the floor.
void validate_floor_plane(const cv::Vec4d& plane, const std::string& field);

// The floor plane the monitor uses: the config's, else the rig's; throws Error if neither has one,
// and FileError naming the config or the rig for a plane validate_floor_plane refuses (the rig's
// is checked even when the config overrides it).
cv::Vec4d resolve_floor_plane(const MonitorConfig& config,
                              const std::optional<cv::Vec4d>& rig_floor_plane);

}  // namespace headloc
