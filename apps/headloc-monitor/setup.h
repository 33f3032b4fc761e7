// The setup page of headloc-monitor (--setup; docs/commissioning.md, "Setup page"; issue 15 item
// 3): the live or replayed left image with the floor grid, a bird's-eye map of the cell from the
// learned background, the hazard, the zones and the people on both, the zones edited by dragging
// and saved into the config file, the hazard placed by a click on the robot base.
//
// The page is plain HTML, JavaScript and CSS from files (web/setup/ in the source tree,
// share/headloc/setup/ installed), served by the live view's server (view_server.h) under
// /setup/. Reads need nothing more than the live view does (loopback by default); every write is
// a POST with "Authorization: Bearer W", W the write token printed on stderr at start.
//
//   GET  /setup/                 the page (index.html, setup.js, setup.css)
//   GET  /setup/geometry.json    camera, floor frame, hazard, the running zones, the file's zones,
//                                the ISO 13855 minimum distance (SetupService::geometry_json)
//   GET  /setup/live.json        the monitor's current step: state, people (SetupState)
//   GET  /setup/map.json         the bird's-eye height map of the background (floor_height_map)
//   GET  /setup/coverage.json    what the cameras see of the floor around the hazard, per cell
//                                and body-part height (coverage.h coverage_json, the running
//                                config's map as --print-coverage computes it) and the start-up
//                                check's verdict (setup_coverage_json)
//   GET  /setup/frame.jpg        the newest left rectified image, without drawings
//   POST /setup/zones            {"zones": [...], "dry_run": false}: validated as at start-up
//                                (the ISO 13855 and the coverage checks included), written
//                                (CONFIG.bak kept, atomic, event "zones_saved")
//   POST /setup/hazard           {"u": px, "v": px, "dry_run": true}: the 3D point of the
//                                disparity around the pixel; written unless dry_run (event
//                                "hazard_set")
//
// What is written applies at the next start: the running monitor keeps the config it started
// with (a half-applied config is never live; docs/safety.md, "The setup page").
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/coverage.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/perception.h"
#include "headloc/monitor/view_server.h"
#include "headloc/monitor/zones.h"

namespace headloc {

// ---- Zones as JSON ----------------------------------------------------------------------------
// The page's zones, the config's keys as JSON: [{"name": "danger", "kind": "stop", "distance_m":
// 1.6}, {"name": ..., "kind": ..., "box": {"x": [min, max], "y": [min, max]}}]. Metres are rounded
// to the millimetre.
nlohmann::ordered_json zones_json(const std::vector<Zone>& zones);

// A POST body {"zones": [...], "dry_run": true|false} (dry_run optional, false). Strict: valid
// UTF-8 JSON, nesting at most 6 deep, no repeated key, no unknown key, every type as above, names
// of 1 to 64 characters without control characters, numbers finite and within 100 m, 1 to 8
// zones. Throws Error naming the field and what was expected. (Whether the zones make a valid
// config -- nesting, kinds, the ISO 13855 check -- is write_config_zones's check.)
struct ZonesRequest {
  std::vector<Zone> zones;
  bool dry_run = false;
};
ZonesRequest parse_zones_request(const std::string& body);

// ---- The config file ---------------------------------------------------------------------------
// The config text with its top-level `zones:` block (the key's line and the indented or list
// lines after it) replaced by one flow line per zone, names quoted; the key's line carries the
// comment. Every other line is kept as it was (comments inside the old block are not). Appended
// when the text has no `zones:`.
std::string replace_config_zones(const std::string& yaml_text, const std::vector<Zone>& zones,
                                 const std::string& comment);

// What the start-up's coverage check needs besides the config (coverage_check.h): the rig, the
// floor the monitor measures on and the learned background (null: none, the view only).
struct SetupCoverageInputs {
  const Rig* rig = nullptr;
  cv::Vec4d floor{0, -1, 0, 1};
  const BackgroundModel* background = nullptr;
};

// The coverage check's verdict for a config on a map of it, as JSON: {"height_m",
// "max_uncovered_stop_share", "warn_only", "occlusion_checked", "passed", "blind": [one
// describe_blind_part() per stop zone over the limit], "zones": [{"name", "kind", "cells",
// "uncovered_share": [per height], "out_of_view_share": [per height]}], "heights_m"}.
nlohmann::ordered_json setup_coverage_json(const MonitorConfig& config, const CoverageMap& map);

struct ZonesWrite {
  MonitorConfig config;        // the file as read back (the new zones)
  std::string stop_zone;       // the stop zone's name
  double reach_m = 0;          // its reach (zone_reach_m) ...
  double minimum_m = 0;        // ... and the ISO 13855 minimum distance S
  bool short_zone = false;     // reach < S (only with allow_short_stop_zone: else refused)
  std::vector<Zone> previous;  // the file's zones before
  bool written = false;        // false for a dry run
  // With coverage inputs: setup_coverage_json of the new config (null without them); its
  // "passed" false only when the config sets coverage.warn_only (else the write is refused).
  nlohmann::ordered_json coverage;
};
// Checks the zones exactly as the monitor does at start-up (the whole new text parsed as a config:
// validate_zones, every key, then enforce_stop_zone: the ISO 13855 minimum distance; with coverage
// not null, then enforce_coverage on monitor_coverage of the new config: a stop zone with more
// than coverage.max_uncovered_stop_share unseen at 1.0 m is refused unless coverage.warn_only)
// and that they read back as given; then, unless dry_run, writes the config (write_config_text:
// CONFIG.bak, atomic). Throws Error (FileError) with the reason; nothing is written then.
// coverage null skips the coverage check (the setup page always gives it).
ZonesWrite write_config_zones(const std::filesystem::path& config_file,
                              const std::vector<Zone>& zones, bool dry_run,
                              const SetupCoverageInputs* coverage);

// ---- The bird's-eye map -----------------------------------------------------------------------
// The learned background seen from above: each background sample (a pixel with a disparity)
// triangulated (rig: focal, principal point, baseline), put on the hazard's floor frame, and
// binned into square cells of cell_m; a cell holds the highest sample's height above the floor.
// Samples more than half_extent_m from the hazard along either axis, or more than 3 m above or
// 0.5 m below the floor, are left out. The grid spans the samples kept.
struct FloorHeightMap {
  double cell_m = 0.1;
  double x_min_m = 0, y_min_m = 0;  // corner of cell (0, 0), floor frame metres
  int cols = 0, rows = 0;
  std::vector<float> height_m;  // rows * cols, row 0 at y_min_m; NaN: no sample in the cell
  int samples = 0;              // samples binned
  float at(int col, int row) const { return height_m[static_cast<std::size_t>(row * cols + col)]; }
};
FloorHeightMap floor_height_map(const BackgroundModel& background, const Rig& rig,
                                const FloorFrame& frame, double cell_m = 0.1,
                                double half_extent_m = 8.0);
// {"cell_m", "x_min_m", "y_min_m", "cols", "rows", "samples", "height_cm": [int or null, ...]}.
nlohmann::ordered_json floor_height_map_json(const FloorHeightMap& map);

// ---- The hazard from a click ------------------------------------------------------------------
// The point of the left rectified frame at pixel (u, v): the median of the valid disparities in
// the (2 half_window + 1)^2 window around it, triangulated. Refused (ok false, refused says why)
// when less than a quarter of the window has a disparity or the pixel is off the image.
struct ClickedPoint {
  bool ok = false;
  std::string refused;
  cv::Vec3d p_left{0, 0, 0};
  double disparity_px = 0;
  int valid = 0, window = 0;  // valid disparities of the window's pixels
};
ClickedPoint point_at_pixel(const cv::Mat& disparity, const Rig& rig, cv::Point2d pixel,
                            int half_window = 7);

// ---- What the run loop shows the page ---------------------------------------------------------
// Thread-safe. The processing thread offers each frame's images and step (the watchdog's thread
// its steps); the server's threads read. Images are copied at most every min_interval (0.2 s), a
// step's JSON built at most every min_interval / 2 unless its state changed: the monitor pays one
// clock reading per frame otherwise.
class SetupState {
 public:
  explicit SetupState(std::chrono::milliseconds min_interval = std::chrono::milliseconds(200));
  void offer_images(const cv::Mat& left_rectified, const cv::Mat& disparity);
  void set_step(const MonitorStep& step);
  void set_ended(const std::string& reason);  // the source ended; the page keeps the last frame
  // {"state", "frame", "frames", "nearest_m", "faults": [...], "people": [{"id", "p_left",
  // "footprint_left": [[x, y, z], ...], "distance_m", "from_head", "coasting", "zone"}],
  // "separation": the dynamic separation's terms (event_log.h json_of) or null, "ended": reason
  // or null}
  std::string live_json() const;
  // The newest image as a JPEG (encoded once per image), or null when none came yet.
  std::shared_ptr<const std::vector<std::uint8_t>> jpeg();
  cv::Mat disparity() const;  // the newest disparity (shared, not to be written), or empty

 private:
  std::chrono::nanoseconds min_interval_;
  std::int64_t next_ns_ = 0;                   // offer_images only (one thread)
  std::atomic<std::int64_t> next_step_ns_{0};  // set_step (two threads)
  std::atomic<int> last_state_{-1};
  mutable std::mutex mutex_;
  cv::Mat image_, disparity_;
  std::uint64_t image_seq_ = 0, jpeg_seq_ = 0;
  std::shared_ptr<const std::vector<std::uint8_t>> jpeg_;
  std::string live_;  // the last step's JSON
  std::string ended_;
};

// The perception pipeline with the setup page's copy of each frame's images.
class SetupPerception : public PerceptionPipeline {
 public:
  SetupPerception(PerceptionPipeline& inner, SetupState& state) : inner_(inner), state_(state) {}
  PerceptionResult process(const StereoFrame& frame, const SearchPlan& search) override;
  std::string describe() const override { return inner_.describe(); }

 private:
  PerceptionPipeline& inner_;
  SetupState& state_;
};

// ---- The page's files and the token -----------------------------------------------------------
// The folder holding index.html: `given` when not empty, else <program>/../share/headloc/setup
// (the build tree's copy, or the installed one). Throws FileError naming where it looked.
std::filesystem::path find_setup_files(const std::filesystem::path& given);
// 32 characters of [0-9a-f] from /dev/urandom (128 bits). Throws Error if it cannot be read.
std::string random_write_token();

// ---- The requests -----------------------------------------------------------------------------
struct SetupServiceOptions {
  std::filesystem::path config_file;  // the config the monitor runs (and the page writes)
  std::filesystem::path events_file;  // the event log (empty: none); appended to
  std::filesystem::path files_dir;    // index.html, setup.js, setup.css
};

class SetupService {
 public:
  // running: the config the monitor started with; floor: the plane it measures on. Reads the
  // page's files (throws FileError when index.html, setup.js or setup.css is missing) and computes
  // the bird's-eye map and the coverage map (of the running hazard and zones) once.
  SetupService(SetupServiceOptions options, const MonitorConfig& running, const Rig& rig,
               const cv::Vec4d& floor, const std::optional<BackgroundModel>& background,
               SetupState& state);
  // For ViewServerContent::handle: the /setup/ paths, nullopt for any other.
  std::optional<HttpAnswer> handle(const HttpRequest& request);
  std::string geometry_json() const;

 private:
  HttpAnswer post_zones(const HttpRequest& request);
  HttpAnswer post_hazard(const HttpRequest& request);
  void log_event(const std::string& event, const nlohmann::ordered_json& fields);

  SetupServiceOptions options_;
  MonitorConfig running_;
  Rig rig_;
  cv::Vec4d floor_;
  SetupState& state_;
  std::map<std::string, std::pair<std::string, std::string>> files_;  // name -> type, content
  std::optional<BackgroundModel> background_;
  std::string map_json_, coverage_json_;
  std::mutex write_mutex_;  // one write of the config (and the event log) at a time
  std::unique_ptr<EventLog> events_;
};

}  // namespace headloc
