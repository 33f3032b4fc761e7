// The run loop's metrics: per-stage latency over a rolling window, frame rate, drops, measured
// response time (capture to outputs written), state and uptime. One RunMetrics is written by the
// processing thread and read by anyone (the HTTP /metrics endpoint, SIGUSR1, the periodic metrics
// event); every method is thread-safe and the writer holds the lock only to copy numbers in.
//
// JSON (metrics_json; the "metrics" event carries the same fields, docs/monitor.md):
//   {"uptime_s": 12.3, "frames": 360, "fps": 29.9, "state": "CLEAR", "nearest_m": 2.1,
//    "faults": [], "frame": "0359", "window_frames": 300,
//    "latency_ms": {"capture_to_processing": {"median": .., "p99": .., "max": ..},
//                   "rectify": {...}, ..., "perception": {...}, "monitor": {...},
//                   "outputs": {...}, "processing": {...}, "response": {...}},
//    "response_max_ms": 61.2,
//    "drops": {"mailbox": 3, "source": 0, "unpaired": 1, "driver": 0}, "timeouts": 0,
//    "watchdog_trips": 0,
//    "camera": {"lost": false, "losses": 0, "recoveries": 0, "reopen_failures": 0, "reason": ""},
//    "separation": {...the last judged frame's terms (event_log.h json_of(SeparationStatus)),
//                   "v_r_unreported_frames": 12}}   (only with dynamic separation on)
#pragma once

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "headloc/io/frame_source.h"
#include "headloc/monitor/monitor.h"

namespace headloc {

struct LatencyStats {
  double median_ms = 0, p99_ms = 0, max_ms = 0;
};
// Median, 99th percentile (both nearest rank, headloc/core/stats.h: always a measured value) and
// maximum; zeros for no values.
LatencyStats latency_stats(std::vector<double> values_ms);

// The last `capacity` values of one latency.
class LatencyWindow {
 public:
  explicit LatencyWindow(std::size_t capacity = 300);
  void add(double ms);
  LatencyStats stats() const;
  std::size_t size() const { return values_.size(); }

 private:
  std::size_t capacity_;
  std::vector<double> values_;
  std::size_t next_ = 0;
};

// Every latency since start in constant memory (a monitor runs for weeks): counts in 0.1 ms
// bins up to 2 s, the exact maximum beside them. Median and p99 are the upper edge of their bin
// (at most 0.1 ms above the exact value); a rank in the last bin (2 s and more) is the maximum.
class LatencyHistogram {
 public:
  static constexpr double kBinMs = 0.1;
  static constexpr int kBins = 20000;
  void add(double ms);
  LatencyStats stats() const;
  std::uint64_t count() const { return count_; }

 private:
  std::vector<std::uint64_t> bins_ = std::vector<std::uint64_t>(kBins, 0);
  std::uint64_t count_ = 0;
  double max_ms_ = 0;
};

// Where the time of one processed frame went, milliseconds.
struct FrameTiming {
  double capture_to_processing_ms = 0;  // capture time to the start of processing (queueing)
  std::vector<std::pair<std::string, double>> stages;  // the pipeline's stages (rectify, ...)
  double perception_ms = 0;                            // the whole pipeline
  double monitor_ms = 0;                               // Monitor::step
  double outputs_ms = 0;                               // status/event logs, MQTT, Modbus
  double processing_ms = 0;                            // perception + monitor
  double response_ms = 0;                              // capture time to outputs written
};

struct CameraHealth {
  bool lost = false;                  // a camera is lost right now (FAULT, reopening)
  std::uint64_t losses = 0;           // times a camera was lost
  std::uint64_t recoveries = 0;       // times the source was reopened
  std::uint64_t reopen_failures = 0;  // reopen attempts that failed
  std::string reason;                 // why it was last lost
};

struct MetricsSnapshot {
  double uptime_s = 0;       // since the RunMetrics was made (steady clock)
  std::uint64_t frames = 0;  // processed frames
  double fps = 0;            // processed frames per second over the window (steady clock)
  SafetyState state = SafetyState::kFault;
  std::optional<double> nearest_m;
  std::vector<Fault> faults;
  std::string frame;                                          // the last step's frame name
  std::size_t window_frames = 0;                              // frames the latency statistics cover
  std::vector<std::pair<std::string, LatencyStats>> latency;  // in the order of the JSON above
  double response_max_ms = 0;                                 // since the start
  std::uint64_t mailbox_dropped = 0;
  SourceStats source;
  std::uint64_t timeouts = 0;
  std::uint64_t watchdog_trips = 0;
  CameraHealth camera;
  // Dynamic separation on: the last judged frame's, and the frames judged with v_max because the
  // robot speed was missing, stale or above v_max.
  std::optional<SeparationStatus> separation;
  std::uint64_t robot_speed_unreported_frames = 0;
};

// The snapshot as a JSON object (the metrics event carries the same fields), and as its text.
nlohmann::ordered_json metrics_json_object(const MetricsSnapshot& m);
std::string metrics_json(const MetricsSnapshot& m);

class RunMetrics {
 public:
  explicit RunMetrics(std::size_t window_frames = 300);

  // A processed frame (the step and where its time went).
  void record_frame(const MonitorStep& step, const FrameTiming& timing);
  // A step without a frame (timeout, lost camera): state and faults only.
  void record_step(const MonitorStep& step);
  void set_drops(std::uint64_t mailbox_dropped, const SourceStats& source, std::uint64_t timeouts);
  void set_watchdog_trips(std::uint64_t trips);
  void set_camera(const CameraHealth& camera);

  MetricsSnapshot snapshot() const;

 private:
  std::size_t window_;
  std::int64_t start_ns_;
  mutable std::mutex mutex_;
  MetricsSnapshot last_;  // counters and state; latency filled by snapshot()
  std::vector<std::pair<std::string, LatencyWindow>> windows_;
  LatencyWindow& window(const std::string& name);
  std::vector<std::int64_t> frame_ns_;  // steady times of the last window_ frames
  std::size_t next_frame_ = 0;
};

}  // namespace headloc
