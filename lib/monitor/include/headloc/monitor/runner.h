// The monitor's run loop: capture on its own thread, processing on the caller's, a watchdog on a
// third; outputs (status log, event log, MQTT, Modbus) fed after every step.
//
// A lost camera (ReadStatus::kLost) is FAULT at the next step (camera_lost, with the reason). With
// RunOptions::reopen_source the run goes on: the outputs keep being fed (FAULT, camera_lost) while
// the capture thread reopens the source with backoff (reopen_min_s doubling to reopen_max_s);
// frames flow again once it is back, and the state machine clears the FAULT only the way it
// allows (hold time, restart interlock). Events: camera_lost, camera_reopen_failed (attempts 1, 2,
// 4, 8, ...), camera_recovered. Without reopen_source the run ends ("camera lost: ...").
//
// Capture never waits for processing on live sources: a one-slot mailbox holds the newest pair and
// a pair overwritten before processing took it is counted as dropped (the newest pair wins when
// processing is late). For --replay-rate max the mailbox is lossless instead (capture waits), so
// every frame is processed.
//
// Time: live, the monitor's clock is the steady clock; on replays it is the frame's recording
// time, so hold times come out the same at any replay speed. With RunOptions::replay_budget_ms
// (--replay-rate max) the time-based faults are judged on the replay clock too (replay_clock.h),
// so a replay's status log is byte-identical on any machine. Dynamic separation's robot
// registers (Modbus 10 and 11) are read at the start of each frame and fed to the monitor at that
// frame's monitor time, so the robot heartbeat's age is judged on the same clock as the hold time.
//
// One state machine for every fault: the watchdog's trip is a step of it (FAULT, watchdog), made
// on the watchdog thread at once, so the outputs show FAULT while the pipeline is still stuck; it
// is left only the way the state machine allows (hold time, restart interlock). Steps (the
// processing thread's and the watchdog's) are decided and published one at a time, under one
// lock. processing_overrun covers perception, the monitor's step and (at the next step) the
// outputs.
//
// The parts (each with its own header and tests): CaptureThread (capture_thread.h: the source,
// the mailbox, reopening), Watchdog (watchdog.h), OutputFanout (output_fanout.h: every output),
// ReplayClock (replay_clock.h). Commands that arrive between steps (SIGUSR1, the reset coil) are
// polled once per loop turn in runner.cc's RunLoop::poll_commands, the place for new ones.
//
// Errors: any exception in the run (an output that cannot be written throws OutputError, a hook
// that throws, an error on the capture or the watchdog thread) reaches one handler, which
// publishes FAULT (run_error) to every output that still works and logs the event "fatal"; then
// run_monitor rethrows it (the program maps OutputError to exit 3, others to 4).
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "headloc/io/frame_source.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/metrics.h"
#include "headloc/monitor/modbus_server.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/mqtt_publisher.h"
#include "headloc/monitor/perception.h"

namespace headloc {

class LiveView;

// Where the run loop reports. Every pointer may be null (that output is off).
struct MonitorOutputs {
  JsonLinesFile* status_log = nullptr;
  EventLog* events = nullptr;
  MqttPublisher* mqtt = nullptr;
  ModbusServer* modbus = nullptr;
  ReplayRecorder* recorder = nullptr;  // written from the capture thread
  RunMetrics* metrics = nullptr;  // updated every step (others may read it); null: a private one
  LiveView* view = nullptr;       // handed each processed frame while it has a viewer
};

struct RunOptions {
  bool lossless = false;                    // capture waits for processing (replay at max rate)
  double metrics_period_s = 10;             // metrics event period (monitor time), seconds, > 0
  std::uint64_t max_frames = 0;             // stop after this many processed frames; 0 = no limit
  const std::atomic<bool>* stop = nullptr;  // set (e.g. by SIGTERM) to stop cleanly
  // Set (e.g. by SIGUSR1) to write a metrics event (and MQTT <prefix>/metrics) at the next step;
  // the run clears it.
  std::atomic<bool>* metrics_request = nullptr;
  // Set (e.g. by SIGUSR2) to re-learn the background (Monitor::request_relearn, source "signal");
  // the run clears it. Modbus coil 9 and MQTT <prefix>/command ask the same.
  std::atomic<bool>* relearn_request = nullptr;
  // Where a re-learned background is written (empty: kept in memory only; run_monitor_app
  // passes the config's background file).
  std::filesystem::path background_path;
  // Called after every step's outputs (tests); may be empty. The watchdog's step calls it from the
  // watchdog thread (frame null), never at the same time as another step. An exception it throws
  // is handled like a failing output.
  std::function<void(const MonitorStep&, const StereoFrame*)> on_step;
  // Called on the watchdog thread in every watchdog period in which the pipeline's steps are on
  // time (systemd's WATCHDOG=1: ServiceNotifier::watchdog); may be empty. Must be quick.
  std::function<void()> on_healthy;
  // Makes a new source after the current one was lost (throws Error while it cannot); empty: a lost
  // camera ends the run. Called on the capture thread.
  std::function<std::unique_ptr<FrameSource>()> reopen_source;
  double reopen_min_s = 0.5;  // first delay before reopening, seconds, (0, reopen_max_s]
  double reopen_max_s = 5.0;  // largest delay (doubling backoff), seconds, [reopen_min_s, 3600]
  // --replay-rate max: > 0 judges the time-based faults (processing_overrun, frame_stale,
  // watchdog) on the replay clock (replay_clock.h) with this declared per-frame processing time,
  // ms, (0, 60000], so that the status log is the same on any machine; needs lossless and frames
  // with recording_time_s. 0: the wall clock (live cameras, fixed-rate replays). With the replay
  // clock the wall-clock watchdog is only a hang guard (kReplayHangGuardMs, or watchdog_ms if
  // longer): it never trips on a slow machine, only on a pipeline that is stuck.
  double replay_budget_ms = 0;
  static constexpr double kReplayHangGuardMs = 10000;
  // Rehearsal only (--replay-reset-at): before processing the replay's frame with this index (0 =
  // the first; needs lossless), the operator's reset is asked for exactly as the Modbus reset coil
  // asks (Monitor::request_reset, a reset_request event with source "replay"), so a replay that
  // needs a reset (the restart interlock, machine volumes) gives the same states on every run.
  std::vector<std::uint64_t> replay_reset_frames;
  void validate() const;
};

struct RunSummary {
  std::uint64_t frames = 0;           // processed
  std::uint64_t mailbox_dropped = 0;  // captured pairs overwritten before processing
  SourceStats source;
  std::uint64_t timeouts = 0;           // waits that ended without a frame
  bool camera_lost = false;             // the run ended because a camera was lost
  std::uint64_t camera_losses = 0;      // times a camera was lost (reopened or not)
  std::uint64_t camera_recoveries = 0;  // times the source was reopened
  std::string end_reason;               // "end of replay", "stopped", "camera lost: ..."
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
