#include "headloc/monitor/runner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <thread>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/capture_thread.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/output_fanout.h"
#include "headloc/monitor/replay_clock.h"
#include "headloc/monitor/watchdog.h"

namespace headloc {

void RunOptions::validate() const {
  require_option(metrics_period_s > 0, "metrics_period_s", std::to_string(metrics_period_s),
                 "> 0 seconds");
  require_option(reopen_max_s <= 3600 && reopen_min_s > 0 && reopen_min_s <= reopen_max_s,
                 "reopen_min_s",
                 std::to_string(reopen_min_s) + " (max " + std::to_string(reopen_max_s) + ")",
                 "0 < reopen_min_s <= reopen_max_s <= 3600 seconds");
  require_option(
      replay_budget_ms == 0 || (lossless && replay_budget_ms > 0 && replay_budget_ms <= 60000),
      "replay_budget_ms", std::to_string(replay_budget_ms),
      "0 (wall clock) or (0, 60000] ms with a lossless replay (--replay-rate max)");
  require_option(replay_reset_frames.empty() || lossless, "replay_reset_frames",
                 std::to_string(replay_reset_frames.size()) + " frames",
                 "none, or a lossless replay (--replay-rate max: every frame is processed, so the "
                 "frame numbers are the replay's)");
}

namespace {

using Clock = std::chrono::steady_clock;
using Json = nlohmann::ordered_json;

// Takes lock within timeout (try_lock every millisecond). Not std::timed_mutex::try_lock_for: it
// waits in pthread_mutex_clocklock, which GCC 12's ThreadSanitizer does not intercept, so every
// lock taken that way looked like an unlock of an unlocked mutex and hid the lock's ordering.
template <typename Duration>
bool try_lock_within(std::unique_lock<std::mutex>& lock, Duration timeout) {
  const auto end = Clock::now() + timeout;
  while (!lock.try_lock()) {
    if (Clock::now() >= end) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

// The first exception of the capture or the watchdog thread, for the processing thread to rethrow
// into the run loop's one handler (an exception escaping a thread would call std::terminate).
class ThreadError {
 public:
  void set(std::exception_ptr e) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!error_) error_ = std::move(e);
    failed_ = true;
  }
  void rethrow_if_set() {
    if (!failed_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    std::rethrow_exception(error_);
  }

 private:
  std::mutex mutex_;
  std::exception_ptr error_;
  std::atomic<bool> failed_{false};
};

std::string what_of(const std::exception_ptr& e) {
  try {
    std::rethrow_exception(e);
  } catch (const std::exception& x) {
    return x.what();
  } catch (...) {
    return "unknown exception";
  }
}

std::string ms_text(double ms) { return fixed(ms, 1) + " ms"; }

bool has_fault(const std::vector<Fault>& faults, FaultCode code) {
  return std::any_of(faults.begin(), faults.end(), [&](const Fault& f) { return f.code == code; });
}

// One run: the processing thread's loop and what it shares with the capture thread, the watchdog
// and the outputs. One step of the state machine and its outputs at a time (step_mutex_): the
// processing thread's and the watchdog's steps reach the outputs in the order the machine made
// them.
class RunLoop {
 public:
  RunLoop(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
          const MonitorOutputs& out, const RunOptions& options);
  RunSummary run();

 private:
  void loop();
  // The commands and events that arrive between steps (capture events, SIGUSR1, the reset coil).
  // New commands (a re-learn request, say) are polled here.
  void poll_commands();
  void log_relearn(const MonitorStep& step);
  void process_frame(const StereoFrame& frame);
  MonitorStep assess(const StereoFrame& frame, std::optional<PerceptionResult>& result,
                     const std::string& error, double t,
                     const std::optional<ReplayClock::FrameTimes>& replay_times);
  void after_frame(const MonitorStep& step, const StereoFrame& frame,
                   const std::optional<PerceptionResult>& result, FrameTiming timing,
                   double processing_ms, double total_ms);
  ReplayClock::FrameTimes replay_step_times(const StereoFrame& frame);
  MonitorStep decide_and_publish(MonitorStep step, const StereoFrame* frame);
  void frameless_step(const std::vector<Fault>& faults);
  bool watchdog_step(const Fault& fault, std::chrono::microseconds wait);
  void log_metrics(double t, bool requested);
  void finish();
  void publish_fatal(const std::exception_ptr& error);
  void stop_threads();

  double frame_time(const StereoFrame& f) const;
  double frameless_time(double deadline_s) const;
  double wall_now_s() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }

  Monitor& monitor_;
  FrameSource& first_source_;
  PerceptionPipeline& perception_;
  const MonitorOutputs& out_;
  const RunOptions& options_;
  const FaultOptions& faults_;
  const std::chrono::milliseconds deadline_;
  RunSummary summary_;
  const Stopwatch wall_;
  const Clock::time_point start_ = Clock::now();
  RunMetrics own_metrics_;
  RunMetrics& metrics_;
  ThreadError thread_error_;
  std::optional<ReplayClock> replay_clock_;  // --replay-rate max (replay_clock.h)
  std::mutex step_mutex_;
  OutputFanout fanout_;

  std::atomic<double> last_t_{0};             // the monitor time of the latest step
  std::atomic<bool> recording_clock_{false};  // the last frame carried its recording time
  std::mutex name_mutex_;
  std::string in_process_;                // the frame inside the pipeline (the watchdog's step)
  std::optional<Fault> pending_overrun_;  // the previous step's outputs overran (next step)
  LatencyHistogram processing_ms_, response_ms_;  // since start, constant memory
  LatencyHistogram period_processing_;            // this metrics period
  std::uint64_t period_frames_ = 0;
  double next_metrics_t_ = 0;
  // Last, so that their threads are joined before anything they use is destroyed.
  CaptureThread capture_;
  Watchdog watchdog_;
};

Watchdog::Hooks watchdog_hooks(RunMetrics& metrics, OutputFanout& fanout, ThreadError& error,
                               std::function<bool(const Fault&, std::chrono::microseconds)> step,
                               std::function<void()> healthy) {
  Watchdog::Hooks h;
  h.healthy = std::move(healthy);
  h.tripped = [&metrics](const Fault&, std::uint64_t trips) { metrics.set_watchdog_trips(trips); };
  h.step = std::move(step);
  h.force = [&fanout] { fanout.force_fault(FaultCode::kWatchdog); };
  h.error = [&error](std::exception_ptr e) { error.set(std::move(e)); };
  return h;
}

RunLoop::RunLoop(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
                 const MonitorOutputs& out, const RunOptions& options)
    : monitor_(monitor),
      first_source_(source),
      perception_(perception),
      out_(out),
      options_(options),
      faults_(monitor.config().faults),
      deadline_(static_cast<long>(std::ceil(monitor.config().faults.frame_deadline_ms))),
      metrics_(out.metrics ? *out.metrics : own_metrics_),
      fanout_(out, options.on_step),
      next_metrics_t_(options.metrics_period_s),
      capture_(source,
               {options.lossless, options.reopen_source, options.reopen_min_s, options.reopen_max_s,
                out.recorder},
               [this](std::exception_ptr e) { thread_error_.set(std::move(e)); }),
      // On the replay clock the replay's own watchdog judges the pipeline (replay_clock.h); this
      // one only guards against a pipeline that is stuck.
      watchdog_(options.replay_budget_ms > 0
                    ? std::max(monitor.config().faults.watchdog_ms, RunOptions::kReplayHangGuardMs)
                    : monitor.config().faults.watchdog_ms,
                options.replay_budget_ms > 0 ? "replay hang guard" : "watchdog_ms",
                watchdog_hooks(
                    metrics_, fanout_, thread_error_,
                    [this](const Fault& f, std::chrono::microseconds wait) {
                      return watchdog_step(f, wait);
                    },
                    options.on_healthy)) {
  if (options.replay_budget_ms > 0) replay_clock_.emplace(options.replay_budget_ms, faults_);
}

double RunLoop::frame_time(const StereoFrame& f) const {
  return f.recording_time_s ? *f.recording_time_s : wall_now_s();
}

// Monitor time of a step without a frame, deadline_s after the last step. Live, it is never
// behind the clock: the waits take longer than their deadline, and a lagging clock would make the
// first frame after an outage look as if the hold time had long passed.
double RunLoop::frameless_time(double deadline_s) const {
  const double t = last_t_ + deadline_s;
  if (recording_clock_) return t;
  return std::max(t, wall_now_s());
}

// The processing thread's steps: the run loop's own faults (a watchdog trip not carried yet, an
// overrun of the previous step with its outputs) join the step, then the one state machine decides
// it and the outputs get it, all under step_mutex_. A step decided before a watchdog trip that came
// meanwhile does not overwrite the FAULT the watchdog published without the lock.
MonitorStep RunLoop::decide_and_publish(MonitorStep step, const StereoFrame* frame) {
  std::unique_lock<std::mutex> lock(step_mutex_);
  // Read before the latch (the watchdog latches before it counts the trip): a trip this step does
  // not carry makes it superseded.
  const std::uint64_t trips_at_decide = watchdog_.trips();
  if (std::optional<Fault> trip = watchdog_.take_latch()) step.faults.push_back(std::move(*trip));
  if (pending_overrun_ && !has_fault(step.faults, FaultCode::kProcessingOverrun))
    step.faults.push_back(*pending_overrun_);
  pending_overrun_.reset();
  // Live, the step counts when it is decided: after a pipeline that hung, the hold time starts
  // when it is back, not when the frame went in.
  if (!recording_clock_) step.t_s = std::max(step.t_s, frameless_time(0));
  step = monitor_.decide(std::move(step));
  last_t_ = step.t_s;
  fanout_.publish(
      step, frame, false,
      [&] { return watchdog_.trips() != trips_at_decide && step.state != SafetyState::kFault; },
      [this] { watchdog_.kick(); });
  return step;
}

// The watchdog's step (watchdog thread): FAULT, the frame stuck in the pipeline. It leaves the
// Modbus heartbeat alone and does not kick the watchdog.
bool RunLoop::watchdog_step(const Fault& fault, std::chrono::microseconds wait) {
  std::unique_lock<std::mutex> lock(step_mutex_, std::defer_lock);
  if (!try_lock_within(lock, wait)) return false;
  std::string name;
  {
    std::lock_guard<std::mutex> n(name_mutex_);
    name = in_process_;
  }
  const MonitorStep step = monitor_.step_without_frame({fault}, frameless_time(0), name);
  fanout_.publish(step, nullptr, true, [] { return false; });
  metrics_.record_step(step);
  return true;
}

// A step without a frame, decided and published; it still updates the metrics (camera health,
// drops), the periodic metrics event and the live view (the FAULT banner on the last image). Its
// outputs may overrun too (the next step says so).
void RunLoop::frameless_step(const std::vector<Fault>& faults) {
  const Stopwatch watch;
  MonitorStep frameless;
  frameless.t_s = last_t_;
  frameless.faults = faults;
  const MonitorStep step = decide_and_publish(std::move(frameless), nullptr);
  metrics_.record_step(step);
  metrics_.set_drops(capture_.mailbox_dropped(), capture_.stats(), summary_.timeouts);
  metrics_.set_camera(capture_.health());
  fanout_.show(step, cv::Mat(), false, 0.0);
  if (last_t_ >= next_metrics_t_) log_metrics(last_t_, false);
  const double ms = watch.elapsed_ms();
  if (!replay_clock_ && ms > faults_.max_processing_ms &&
      !has_fault(step.faults, FaultCode::kProcessingOverrun))
    pending_overrun_ = Fault{FaultCode::kProcessingOverrun,
                             "a step without a frame: outputs " + ms_text(ms) +
                                 " > max_processing_ms " + fixed(faults_.max_processing_ms, 1)};
}

// The metrics event (periodic, or requested): the period's fields, then the snapshot. A periodic
// one starts the next period.
void RunLoop::log_metrics(double t, bool requested) {
  metrics_.set_drops(capture_.mailbox_dropped(), capture_.stats(), summary_.timeouts);
  metrics_.set_camera(capture_.health());
  const MetricsSnapshot m = metrics_.snapshot();
  const LatencyStats s = period_processing_.stats();
  Json fields{{"requested", requested},
              {"period_frames", period_frames_},
              {"processing_median_ms", round_to(s.median_ms, 2)},
              {"processing_p99_ms", round_to(s.p99_ms, 2)},
              {"source_dropped", m.source.dropped},
              {"mailbox_dropped", m.mailbox_dropped}};
  fields.update(metrics_json_object(m));
  fanout_.log_event(t, "metrics", fields);
  fanout_.publish_metrics(m);
  if (requested) return;
  period_processing_ = LatencyHistogram();
  period_frames_ = 0;
  next_metrics_t_ = t + options_.metrics_period_s;
}

void RunLoop::poll_commands() {
  for (const CaptureEvent& e : capture_.take_events()) fanout_.log_event(last_t_, e.name, e.fields);
  if (options_.metrics_request && options_.metrics_request->exchange(false))
    log_metrics(last_t_, true);
  // A press and release of the reset coil (modbus_server.h): logged with the client, then handed
  // to the state machine, whose own "reset" event says whether it was accepted.
  if (out_.modbus)
    if (const std::optional<ResetRequest> r = out_.modbus->take_reset_request()) {
      fanout_.log_event(last_t_, "reset_request",
                        Json{{"source", "modbus"},
                             {"client", r->client_address},
                             {"client_port", r->client_port},
                             {"press_ms", std::llround(r->press_ms)}});
      monitor_.request_reset();
    }
  // Background re-learning on command (Modbus coil 9, MQTT <prefix>/command, a signal): logged
  // with who asked, then handed to the monitor, whose step says whether it started.
  std::vector<std::string> asked;
  if (out_.modbus)
    if (const std::optional<ResetRequest> r = out_.modbus->take_relearn_request())
      asked.push_back("modbus " + r->client_address + ":" + std::to_string(r->client_port));
  if (out_.mqtt && out_.mqtt->take_relearn_request()) asked.push_back("mqtt");
  if (options_.relearn_request && options_.relearn_request->exchange(false))
    asked.push_back("signal");
  for (const std::string& source : asked) {
    fanout_.log_event(last_t_, "background_relearn",
                      Json{{"status", "requested"}, {"source", source}});
    monitor_.request_relearn(source);
  }
}

// A step that started, restarted, refused or finished a re-learning: the new background is
// written to the config's file (a failed write is noted; the model stays in memory) and logged.
void RunLoop::log_relearn(const MonitorStep& step) {
  if (!step.relearn) return;
  std::string detail = step.relearn->detail;
  if (step.learned_background && !options_.background_path.empty()) {
    try {
      write_background(*step.learned_background, options_.background_path);
      detail += "; written to " + options_.background_path.string();
    } catch (const Error& e) {
      detail += std::string("; not written: ") + e.what();  // in memory, lost at restart
    }
  }
  fanout_.log_event(
      step.t_s, "background_relearn",
      Json{{"status", step.relearn->status}, {"source", step.relearn->source}, {"detail", detail}});
}

// The replay clock's times of the next frame; its frameless stale steps (a gap in the recording)
// and its watchdog step (a budget longer than watchdog_ms) come first, as they would live.
ReplayClock::FrameTimes RunLoop::replay_step_times(const StereoFrame& frame) {
  if (!frame.recording_time_s)
    throw Error("replay clock: frame " + frame.name + " has no recording time");
  ReplayClock::FrameTimes times = replay_clock_->frame(*frame.recording_time_s);
  for (const double stale_t : times.stale_steps_s) {
    ++summary_.timeouts;
    last_t_ = stale_t;
    frameless_step({replay_clock_->stale_fault()});
  }
  if (times.watchdog_trip_s) {
    std::unique_lock<std::mutex> lock(step_mutex_);
    metrics_.set_watchdog_trips(watchdog_.count_trip());
    const MonitorStep step =
        monitor_.step_without_frame({replay_clock_->watchdog_fault(times)}, last_t_, frame.name);
    fanout_.publish(step, nullptr, true, [] { return false; });
    metrics_.record_step(step);
  }
  return times;
}

// Monitor::assess, and the run loop's overrun of the whole step (perception and the monitor's
// judgement; the outputs' share comes at the next step). On the replay clock the frame's capture
// times and the time it is judged are replay time (its age comes from the simulated queue and
// budget), the pipeline's time is the budget, and the replay clock's own faults join.
MonitorStep RunLoop::assess(const StereoFrame& frame, std::optional<PerceptionResult>& result,
                            const std::string& error, double t,
                            const std::optional<ReplayClock::FrameTimes>& replay_times) {
  if (!replay_times)
    return monitor_.assess(frame, result ? &*result : nullptr, error, steady_now_ns(), t);
  StereoFrame judged = frame;  // shares the images
  judged.t_left_ns = ReplayClock::to_ns(*frame.recording_time_s);
  judged.t_right_ns = judged.t_left_ns + (frame.t_right_ns - frame.t_left_ns);
  if (result) result->time_ms = replay_clock_->budget_ms();
  MonitorStep assessed = monitor_.assess(judged, result ? &*result : nullptr, error,
                                         ReplayClock::to_ns(replay_times->judged_s), t);
  // The replay clock's overrun replaces the one check_result found in the budget: one fault, its
  // detail naming the replay clock.
  std::erase_if(assessed.faults,
                [](const Fault& f) { return f.code == FaultCode::kProcessingOverrun; });
  for (Fault& f : replay_clock_->faults(*replay_times))
    if (!has_fault(assessed.faults, f.code)) assessed.faults.push_back(std::move(f));
  return assessed;
}

void RunLoop::process_frame(const StereoFrame& frame) {
  // Rehearsal (--replay-reset-at): the operator's reset, the reset coil's path, at this frame.
  if (std::find(options_.replay_reset_frames.begin(), options_.replay_reset_frames.end(),
                summary_.frames) != options_.replay_reset_frames.end()) {
    fanout_.log_event(
        last_t_, "reset_request",
        Json{{"source", "replay"}, {"frame", frame.name}, {"index", summary_.frames}});
    monitor_.request_reset();
  }
  std::optional<ReplayClock::FrameTimes> replay_times;
  if (replay_clock_) replay_times = replay_step_times(frame);
  Stopwatch watch;
  FrameTiming timing;
  timing.capture_to_processing_ms = static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6;
  const double t = frame_time(frame);
  recording_clock_ = frame.recording_time_s.has_value();
  // Dynamic separation: the robot registers the PLC wrote, copied under the server's mutex (never
  // a wait for a client), taken at this frame's monitor time (the recording's on replays).
  if (out_.modbus && monitor_.separation_enabled())
    if (const std::optional<RobotRegisters> r = out_.modbus->robot_registers())
      monitor_.robot_speed_reading(r->speed_mm_s, r->heartbeat, t);
  last_t_ = t;
  {
    std::lock_guard<std::mutex> n(name_mutex_);
    in_process_ = frame.name;
  }
  const SearchPlan plan = monitor_.plan_search(t);
  std::optional<PerceptionResult> result;
  std::string error;
  try {
    result = perception_.process(frame, plan);
  } catch (const std::exception& e) {
    error = e.what();
  }
  const double perception_ms = watch.elapsed_ms();
  if (result) {
    timing.perception_ms = result->time_ms;
    timing.stages = result->stage_ms;
  }
  MonitorStep assessed = assess(frame, result, error, t, replay_times);
  const double ms = watch.elapsed_ms();  // perception + monitor
  // The response-time budget covers the whole step, whatever the pipeline reports.
  if (!replay_clock_ && ms > faults_.max_processing_ms &&
      !has_fault(assessed.faults, FaultCode::kProcessingOverrun))
    assessed.faults.push_back(
        {FaultCode::kProcessingOverrun, "processing " + ms_text(ms) + " (perception " +
                                            ms_text(perception_ms) + ", monitor " +
                                            ms_text(ms - perception_ms) + ") > max_processing_ms " +
                                            fixed(faults_.max_processing_ms, 1)});
  thread_error_.rethrow_if_set();  // the watchdog failed while perception ran
  Stopwatch outputs_watch;
  const MonitorStep step = decide_and_publish(std::move(assessed), &frame);
  log_relearn(step);
  timing.outputs_ms = outputs_watch.elapsed_ms();
  after_frame(step, frame, result, timing, ms, watch.elapsed_ms());
}

// A processed frame's metrics, live view and statistics; an overrun of the step with its outputs
// goes to the next step.
void RunLoop::after_frame(const MonitorStep& step, const StereoFrame& frame,
                          const std::optional<PerceptionResult>& result, FrameTiming timing,
                          double processing_ms, double total_ms) {
  timing.response_ms = static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6;
  timing.processing_ms = processing_ms;
  timing.monitor_ms = step.monitor_ms;
  metrics_.record_frame(step, timing);
  const bool rectified = result && !result->left_rectified.empty();
  fanout_.show(step, rectified ? result->left_rectified : frame.left, rectified,
               timing.response_ms);
  response_ms_.add(timing.response_ms);
  processing_ms_.add(processing_ms);
  period_processing_.add(processing_ms);
  ++period_frames_;
  ++summary_.frames;
  if (!replay_clock_ && total_ms > faults_.max_processing_ms &&
      !has_fault(step.faults, FaultCode::kProcessingOverrun))
    pending_overrun_ = Fault{FaultCode::kProcessingOverrun,
                             "frame " + step.frame + ": " + ms_text(total_ms) +
                                 " with its outputs (outputs " + ms_text(total_ms - processing_ms) +
                                 ") > max_processing_ms " + fixed(faults_.max_processing_ms, 1)};
  if (step.t_s >= next_metrics_t_) log_metrics(step.t_s, false);
}

void RunLoop::loop() {
  while (true) {
    thread_error_.rethrow_if_set();
    if (options_.stop && *options_.stop) {
      summary_.end_reason = "stopped";
      return;
    }
    if (options_.max_frames && summary_.frames >= options_.max_frames) {
      summary_.end_reason = "frame limit";
      return;
    }
    poll_commands();
    std::optional<FrameRead> item = capture_.take(deadline_);
    // On the replay clock a slow capture (decoding) is no fault: the replay's time stands still.
    if (!item && replay_clock_) continue;
    if (!item) {
      ++summary_.timeouts;
      last_t_ = frameless_time(faults_.frame_deadline_ms / 1000.0);
      const CameraHealth camera = capture_.health();
      frameless_step({camera.lost
                          ? Fault{FaultCode::kCameraLost,
                                  camera.reason + " (reopening, " +
                                      std::to_string(camera.reopen_failures) + " failed attempts)"}
                          : Fault{FaultCode::kFrameStale,
                                  "no frame for " + std::to_string(deadline_.count()) + " ms"}});
      continue;
    }
    if (item->status == ReadStatus::kEnd) {
      summary_.end_reason = "end of replay";
      return;
    }
    if (item->status == ReadStatus::kLost) {
      ++summary_.camera_losses;
      last_t_ = frameless_time(0);
      fanout_.log_event(last_t_, "camera_lost",
                        Json{{"reason", item->message}, {"reopen", bool(options_.reopen_source)}});
      frameless_step({{FaultCode::kCameraLost, item->message}});
      if (options_.reopen_source) continue;
      summary_.camera_lost = true;
      summary_.end_reason = "camera lost: " + item->message;
      return;
    }
    process_frame(item->frame);
  }
}

void RunLoop::stop_threads() {
  capture_.stop();
  watchdog_.stop();
}

void RunLoop::finish() {
  stop_threads();
  thread_error_.rethrow_if_set();
  for (const CaptureEvent& e : capture_.take_events()) fanout_.log_event(last_t_, e.name, e.fields);
  summary_.mailbox_dropped = capture_.mailbox_dropped();
  summary_.source = capture_.stats();
  summary_.camera_recoveries = capture_.health().recoveries;
  summary_.final_state = monitor_.state();
  summary_.watchdog_trips = watchdog_.trips();
  summary_.state_changes = fanout_.state_changes();
  summary_.processing = processing_ms_.stats();
  summary_.response = response_ms_.stats();
  summary_.wall_s = wall_.elapsed_ms() / 1000.0;
  metrics_.set_drops(summary_.mailbox_dropped, summary_.source, summary_.timeouts);
  metrics_.set_camera(capture_.health());
  fanout_.log_event(last_t_, "stop",
                    Json{{"reason", summary_.end_reason},
                         {"frames", summary_.frames},
                         {"source_dropped", summary_.source.dropped},
                         {"mailbox_dropped", summary_.mailbox_dropped},
                         {"camera_losses", summary_.camera_losses},
                         {"camera_recoveries", summary_.camera_recoveries},
                         {"processing_median_ms", round_to(summary_.processing.median_ms, 2)},
                         {"processing_p99_ms", round_to(summary_.processing.p99_ms, 2)}});
}

// The one handler: whatever escapes the run loop (an output that cannot be written, a failing
// hook, an error of the capture or the watchdog thread) makes a FAULT step (run_error) that goes
// to every output that still works, and the event "fatal"; the caller then rethrows. It waits for
// the step lock only boundedly: the logs are left alone while another thread holds it.
void RunLoop::publish_fatal(const std::exception_ptr& error) {
  const std::string what = what_of(error);
  std::unique_lock<std::mutex> lock(step_mutex_, std::defer_lock);
  const bool locked = try_lock_within(lock, std::chrono::seconds(1));
  std::optional<MonitorStep> step;
  try {
    step = monitor_.step_without_frame({{FaultCode::kRunError, what}}, frameless_time(0), "");
  } catch (...) {
  }
  fanout_.publish_fatal(step, what, step ? step->t_s : last_t_.load(), locked);
}

RunSummary RunLoop::run() {
  try {
    fanout_.log_event(
        0, "start",
        Json{{"source", first_source_.describe()},
             {"pipeline", perception_.describe()},
             {"clock", replay_clock_ ? "replay, budget " + fixed(replay_clock_->budget_ms(), 1) +
                                           " ms per frame"
                                     : std::string("wall")}});
    capture_.start();
    watchdog_.start();
    loop();
    finish();
  } catch (...) {
    publish_fatal(std::current_exception());
    stop_threads();
    throw;
  }
  return summary_;
}

}  // namespace

RunSummary run_monitor(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
                       const MonitorOutputs& outputs, const RunOptions& options) {
  options.validate();
  RunLoop loop(monitor, source, perception, outputs, options);
  return loop.run();
}

}  // namespace headloc
