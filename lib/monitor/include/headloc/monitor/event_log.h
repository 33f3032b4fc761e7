// Durable JSON-lines logs: every line is written and flushed (fflush, no fsync) before the call
// returns, so a crash of the monitor loses nothing already reported. A line that cannot be written
// (a full disk) throws OutputError naming the file: an unwritable log is a fault, never ignored.
//
// Status log (--status-log), one line per processed frame, exactly:
//   {"frame": "0007", "state": "CLEAR", "nearest_m": 1.23, "faults": ["left_black"]}
// (nearest_m null when nobody is seen). With dynamic separation on (config.separation) a judged
// frame's line also has "separation" (json_of(SeparationStatus) below) after "faults"; with machine
// volumes (config.machine_volumes) an assessed frame's line ends with "machine_volumes": [{"name":
// "arm", "suspect": false, "machine_blobs": 1}, ...] (one per volume, config order); with attention
// on (config.attention) a judged frame's line ends with "attention" (json_of(AttentionStatus)
// below). Also a line
// per watchdog trip (the frame stuck in the pipeline, FAULT, ["watchdog"]) and one for the error
// that ends a run (frame "", ["run_error"]).
//
// Every line is built as a nlohmann::ordered_json (the documented field order) and written by
// json_text() with ", " and ": " between items, as Python's json.dumps writes it; numbers are
// rounded when built (metres and seconds to 3 decimals, milliseconds to 2) and written as
// nlohmann writes them (the shortest text that reads back to the same double: 0.84, 2.0).
//
// Event log (--events), one object per event, each with "t" (monitor seconds), "wall" (the wall
// clock when it was written, ISO 8601 UTC with milliseconds: "2026-12-16T21:03:04.123Z"; not in
// the status log, which stays the same on any machine), "event", and "frame" where a frame has it:
//   {"event": "start", ...config summary}
//   {"event": "state", "from": "CLEAR", "to": "STOP", "reason": "...", "people": [...], "faults":
//   [...]}
//   {"event": "fault", "code": "left_black", "detail": "...", "active": true|false}
//   {"event": "track", "id": 3, "action": "born"|"died", "distance_m": 2.1}
//   {"event": "robot_speed", "reported": true|false, "v_r": 1.5, "why": "..."}
//                                        (dynamic separation: the first judged frame, and whenever
//                                         the robot speed becomes reported or v_max)
//   {"event": "attention", "track": 3, "from": "unknown", "to": "away", "angle_deg": 112.5,
//    "distance_m": 1.4}           (attention on: a head track's attention changed; attention.h)
//   {"event": "pose_error", "errors": ["head 0: ..."], "active": true|false}   (attention on: the
//    frame's pose estimation errors changed; those heads' attention is unknown; empty, inactive,
//    when they stop)
//   {"event": "reset", "accepted": true|false, "reason": "accepted: ..."|"refused: ..."}
//                                        (every reset request, whatever it came to)
//   {"event": "reset_request", "source": "modbus"|"replay", ...}   (before the reset it asks for)
//   {"event": "machine_volume_suspect", "name": "arm", "reason": "..."}   (start-up, a person
//                                        touching it, a re-learned background: machine_volumes.h)
//   {"event": "machine_volume_cleared", "name": "arm", "reason": "the operator's reset"}
//   {"event": "metrics", "requested": false|true, ...}   (every metrics period and on request;
//                                                          metrics.h has the fields)
//   {"event": "camera_lost", "reason": "...", "reopen": true}
//   {"event": "camera_reopen_failed", "attempt": 1, "error": "...", "next_retry_s": 1.0}
//   {"event": "camera_recovered", "attempts": 3, "after_s": 2.1, "source": "..."}
//   {"event": "stop", "reason": "end of replay", ...source stats}
//   {"event": "fatal", "error": "..."}  (an unexpected error ended the run; FAULT was published)
#pragma once

#include <cstdio>
#include <ctime>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "headloc/core/format.h"  // round_to
#include "headloc/monitor/monitor.h"

namespace headloc {

// JSON text of j with the separators of every headloc log line (", " and ": "; no newline).
// Invalid UTF-8 in strings is replaced (U+FFFD), never an exception.
std::string json_text(const nlohmann::ordered_json& j);

// JSON values of the monitor's types.
nlohmann::ordered_json json_of(const std::vector<Fault>& faults);  // ["code", ...]
nlohmann::ordered_json json_of(const std::vector<PersonStatus>& people);
nlohmann::ordered_json json_of(const std::optional<double>& metres);  // 3 decimals, or null
// {"s_p", "s_h", "s_r", "s_s", "c", "z_d", "z_r" (m), "v_h", "v_r" (m/s), "v_r_reported",
//  "v_r_why" ("" when reported), "person_speed_mps" (tracked, or null), "distance_m" (the
//  deciding person's floor distance, or null), "person_margin_m", "track", "demand"}
nlohmann::ordered_json json_of(const SeparationStatus& separation);
// [{"name", "suspect", "machine_blobs"}, ...]
nlohmann::ordered_json json_of(const std::vector<MachineVolumeStatus>& volumes);
// {"not_facing_in_slow_stop", "facing", "away", "unknown", "people": [{"track", "attention"
//  ("facing", "away", "unknown"), "angle_deg" (or null), "distance_m", "pose_deg" ([yaw, pitch,
//  roll], only with a pose)}, ...] (every person with an attention: head tracks and foreground
//  volumes, the latter track 0), "rule" (only when the zone rule made the demand stricter)}
nlohmann::ordered_json json_of(const AttentionStatus& attention,
                               const std::vector<PersonStatus>& people);
// {"track", "from", "to", "angle_deg", "distance_m"}
nlohmann::ordered_json json_of(const AttentionStatus::Change& change);

// Text helpers (through json_text).
std::string json_string(const std::string& s);  // quoted and escaped
std::string json_people(const std::vector<PersonStatus>& people);
std::string json_faults(const std::vector<Fault>& faults);  // ["code", ...]

// The status line of one step (no newline).
std::string status_line(const MonitorStep& step);

// Wall-clock time as ISO 8601 UTC with milliseconds ("2026-12-16T21:03:04.123Z").
std::string iso8601_utc(std::timespec wall);
std::string iso8601_utc_now();

// An event object: {"t": t_s, "event": event, ...fields} (fields an object, or null for none).
// with_wall adds "wall" (iso8601_utc_now()) after "t".
nlohmann::ordered_json event_json(double t_s, const std::string& event,
                                  const nlohmann::ordered_json& fields, bool with_wall);

// An append-only JSON-lines file, flushed per line. Not thread-safe; one writer thread.
class JsonLinesFile {
 public:
  // Opens for appending (truncate = false) or anew. Throws FileError.
  JsonLinesFile(const std::filesystem::path& path, bool truncate);
  ~JsonLinesFile();
  JsonLinesFile(const JsonLinesFile&) = delete;
  JsonLinesFile& operator=(const JsonLinesFile&) = delete;
  // Writes one line (a JSON object without the newline) and flushes it. Throws OutputError naming
  // the file if it could not be written or flushed.
  void write(const std::string& json_object);
  std::size_t lines() const { return lines_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::FILE* file_ = nullptr;
  std::size_t lines_ = 0;
};

// Writes the events of each step: state changes (with reasons, people and faults), faults that
// appear and disappear, track births and deaths, reset requests.
class EventLog {
 public:
  explicit EventLog(const std::filesystem::path& path) : file_(path, false) {}
  void log_step(const MonitorStep& step);
  // One event; fields is an object (or null).
  void log(double t_s, const std::string& event, const nlohmann::ordered_json& fields);
  // The same with fields as a JSON object body without braces ("\"a\": 1, \"b\": 2"); throws
  // headloc::Error if it does not parse.
  void log(double t_s, const std::string& event, const std::string& fields);
  void log(double t_s, const std::string& event, const char* fields) {
    log(t_s, event, std::string(fields));
  }
  std::size_t lines() const { return file_.lines(); }

 private:
  JsonLinesFile file_;
  std::map<FaultCode, std::string> active_faults_;
  std::vector<std::string> pose_errors_;      // as last logged (pose_error events)
  std::optional<bool> robot_speed_reported_;  // as last logged (robot_speed events)
};

}  // namespace headloc
