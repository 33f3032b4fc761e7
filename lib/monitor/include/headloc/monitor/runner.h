// The monitor's run loop: capture on its own thread, processing on the caller's, a watchdog on a
// third; outputs (status log, event log, MQTT, Modbus) fed after every step.
//
// Capture never waits for processing on live sources: a one-slot mailbox holds the newest pair and
// a pair overwritten before processing took it is counted as dropped (the newest pair wins when
// processing is late). For --replay-rate max the mailbox is lossless instead (capture waits), so
// every frame is processed.
//
// Time: live, the monitor's clock is the steady clock; on replays it is the frame's recording
// time, so hold times (and so every state) come out the same at any replay speed.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "headloc/io/frame_source.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/modbus_server.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/mqtt_publisher.h"
#include "headloc/monitor/perception.h"

namespace headloc {

// Where the run loop reports. Every pointer may be null (that output is off).
struct MonitorOutputs {
  JsonLinesFile* status_log = nullptr;
  EventLog* events = nullptr;
  MqttPublisher* mqtt = nullptr;
  ModbusServer* modbus = nullptr;
  ReplayRecorder* recorder = nullptr;  // written from the capture thread
};

struct RunOptions {
  bool lossless = false;                    // capture waits for processing (replay at max rate)
  double metrics_period_s = 10;             // metrics event period (monitor time), seconds, > 0
  std::uint64_t max_frames = 0;             // stop after this many processed frames; 0 = no limit
  const std::atomic<bool>* stop = nullptr;  // set (e.g. by SIGTERM) to stop cleanly
  // Called after every step (tests, live view); may be empty.
  std::function<void(const MonitorStep&, const StereoFrame*)> on_step;
};

struct LatencyStats {
  double median_ms = 0, p99_ms = 0, max_ms = 0;
};
LatencyStats latency_stats(std::vector<double> values_ms);

struct RunSummary {
  std::uint64_t frames = 0;           // processed
  std::uint64_t mailbox_dropped = 0;  // captured pairs overwritten before processing
  SourceStats source;
  std::uint64_t timeouts = 0;  // waits that ended without a frame
  bool camera_lost = false;
  std::string end_reason;  // "end of replay", "stopped", "camera lost: ..."
  SafetyState final_state = SafetyState::kFault;
  std::uint64_t state_changes = 0;
  std::uint64_t watchdog_trips = 0;
  LatencyStats processing;  // perception + monitor per frame
  LatencyStats response;    // capture time to outputs written
  double wall_s = 0;
};

RunSummary run_monitor(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
                       const MonitorOutputs& outputs, const RunOptions& options);

// The MQTT state message of a step.
std::string mqtt_state_json(const MonitorStep& step);

}  // namespace headloc
