#include "headloc/monitor/runner.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <functional>
#include <limits>
#include <mutex>
#include <thread>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/live_view.h"

namespace headloc {

namespace {

using Clock = std::chrono::steady_clock;

// One-slot mailbox between capture and processing.
class Mailbox {
 public:
  explicit Mailbox(bool lossless) : lossless_(lossless) {}

  // Returns false if closed. Only a newer frame replaces an untaken frame: the end of a replay or
  // a lost camera waits until processing has taken the last frame (else a fixed-rate replay would
  // lose its last frame, and a lost camera the frame before the loss), and nothing replaces an
  // untaken end or loss (its event and FAULT must not be lost).
  bool put(FrameRead item, const std::atomic<bool>& stop) {
    std::unique_lock<std::mutex> lock(mutex_);
    const auto must_wait = [&] {
      return full_ && (lossless_ || item.status != ReadStatus::kFrame ||
                       item_.status != ReadStatus::kFrame);  // nor replaces an untaken loss
    };
    while (must_wait() && !closed_ && !stop)
      not_full_.wait_for(lock, std::chrono::milliseconds(50));
    if (closed_ || stop) return false;
    if (full_) ++overwritten_;
    item_ = std::move(item);
    full_ = true;
    not_empty_.notify_one();
    return true;
  }
  // nullopt on timeout.
  std::optional<FrameRead> take(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!not_empty_.wait_for(lock, timeout, [&] { return full_; })) return std::nullopt;
    full_ = false;
    not_full_.notify_one();
    return std::move(item_);
  }
  void close() {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    not_full_.notify_all();
  }
  std::uint64_t overwritten() {
    std::lock_guard<std::mutex> lock(mutex_);
    return overwritten_;
  }

 private:
  bool lossless_;
  std::mutex mutex_;
  std::condition_variable not_empty_, not_full_;
  FrameRead item_;
  bool full_ = false, closed_ = false;
  std::uint64_t overwritten_ = 0;
};

}  // namespace

void RunOptions::validate() const {
  require_option(metrics_period_s > 0, "metrics_period_s", std::to_string(metrics_period_s),
                 "> 0 seconds");
  require_option(reopen_max_s <= 3600 && reopen_min_s > 0 && reopen_min_s <= reopen_max_s,
                 "reopen_min_s",
                 std::to_string(reopen_min_s) + " (max " + std::to_string(reopen_max_s) + ")",
                 "0 < reopen_min_s <= reopen_max_s <= 3600 seconds");
}

std::string mqtt_state_json(const MonitorStep& step) {
  return "{\"state\": " + json_string(std::string(to_string(step.state))) +
         ", \"nearest_m\": " + (step.nearest_m ? json_number(*step.nearest_m) : "null") +
         ", \"faults\": " + json_faults(step.faults) + ", \"frame\": " + json_string(step.frame) +
         ", \"t\": " + json_number(step.t_s) + "}";
}

namespace {

// What the capture thread tells the processing thread about the source (lost, reopened), and the
// source's statistics (the capture thread owns the source: nobody else calls it).
class SourceWatch {
 public:
  void set_stats(const SourceStats& s) {
    std::lock_guard<std::mutex> lock(mutex_);
    stats_ = s;
  }
  SourceStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }
  void lost(const std::string& reason) {
    std::lock_guard<std::mutex> lock(mutex_);
    health_.lost = true;
    ++health_.losses;
    health_.reason = reason;
  }
  // An event (name, JSON fields) for the processing thread to log.
  void event(std::string name, std::string fields) {
    std::lock_guard<std::mutex> lock(mutex_);
    events_.emplace_back(std::move(name), std::move(fields));
  }
  void reopen_failed() {
    std::lock_guard<std::mutex> lock(mutex_);
    ++health_.reopen_failures;
  }
  void recovered() {
    std::lock_guard<std::mutex> lock(mutex_);
    health_.lost = false;
    ++health_.recoveries;
  }
  CameraHealth health() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return health_;
  }
  std::vector<std::pair<std::string, std::string>> take_events() {
    std::lock_guard<std::mutex> lock(mutex_);
    return std::exchange(events_, {});
  }

 private:
  mutable std::mutex mutex_;
  SourceStats stats_;
  CameraHealth health_;
  std::vector<std::pair<std::string, std::string>> events_;
};

SourceStats operator+(SourceStats a, const SourceStats& b) {
  a.delivered += b.delivered;
  a.dropped += b.dropped;
  a.unpaired += b.unpaired;
  a.driver_dropped += b.driver_dropped;
  return a;
}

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

// Sleeps up to seconds, waking early when stop is set.
void sleep_unless(const std::atomic<bool>& stop, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  while (!stop && Clock::now() < end)
    std::this_thread::sleep_for(
        std::min<Clock::duration>(std::chrono::milliseconds(20),
                                  std::chrono::duration_cast<Clock::duration>(end - Clock::now())));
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

std::string ms_text(double ms) { return json_number(ms, 1) + " ms"; }

bool has_fault(const std::vector<Fault>& faults, FaultCode code) {
  return std::any_of(faults.begin(), faults.end(), [&](const Fault& f) { return f.code == code; });
}

}  // namespace

RunSummary run_monitor(Monitor& monitor, FrameSource& first_source, PerceptionPipeline& perception,
                       const MonitorOutputs& out, const RunOptions& options) {
  options.validate();
  RunSummary summary;
  const Stopwatch wall;
  const FaultOptions& fault_options = monitor.config().faults;
  const auto deadline =
      std::chrono::milliseconds(static_cast<long>(std::ceil(fault_options.frame_deadline_ms)));
  std::atomic<bool> stop_capture{false};
  Mailbox mailbox(options.lossless);
  // One step of the state machine and its outputs at a time: the processing thread's and the
  // watchdog's steps reach the outputs in the order the machine made them. Lock order: step_mutex,
  // then log_mutex.
  std::mutex step_mutex;
  std::mutex log_mutex;  // the event log: steps write it under step_mutex, other events alone
  RunMetrics own_metrics;
  RunMetrics& metrics = out.metrics ? *out.metrics : own_metrics;
  SourceWatch watch_source;
  ThreadError thread_error;

  const auto start = Clock::now();
  std::atomic<double> last_t{0};             // the monitor time of the latest step
  std::atomic<bool> recording_clock{false};  // the last frame carried its recording time (a replay)
  auto monitor_time = [&](const StereoFrame* f) {
    if (f && f->recording_time_s) return *f->recording_time_s;
    if (f) return std::chrono::duration<double>(Clock::now() - start).count();
    return last_t.load();
  };
  // Monitor time of a step without a frame, deadline_s after the last step. Live, it is never
  // behind the clock: the waits take longer than their deadline, and a lagging clock would make
  // the first frame after an outage look as if the hold time had long passed.
  auto frameless_time = [&](double deadline_s) {
    const double t = last_t + deadline_s;
    if (recording_clock) return t;
    return std::max(t, std::chrono::duration<double>(Clock::now() - start).count());
  };

  auto log_event = [&](double t, const std::string& event, const std::string& fields) {
    std::lock_guard<std::mutex> lock(log_mutex);
    if (out.events) out.events->log(t, event, fields);
    if (out.mqtt)
      out.mqtt->publish_event("{\"t\": " + json_number(t) + ", \"event\": " + json_string(event) +
                              (fields.empty() ? "" : ", " + fields) + "}");
  };

  // What the watchdog shares with the processing thread.
  std::atomic<std::int64_t> last_kick_ns{steady_now_ns()};  // the last processing step's outputs
  std::atomic<std::uint64_t> trips{0};
  std::mutex latch_mutex;
  std::optional<Fault> watchdog_latch;  // a trip no processing step has carried yet
  std::mutex name_mutex;
  std::string in_process;  // the frame inside the pipeline now (for the watchdog's step)

  // The outputs of one step, with step_mutex held. A processing step decided before a watchdog
  // trip that came meanwhile does not overwrite the FAULT the watchdog published without the lock
  // (its network outputs are skipped; the next step carries the trip). The watchdog's own step
  // leaves the Modbus heartbeat alone (it counts processed frames) and does not kick the watchdog.
  auto publish = [&](const MonitorStep& step, const StereoFrame* frame,
                     std::uint64_t trips_at_decide, bool from_watchdog) {
    const auto superseded = [&] {
      return !from_watchdog && trips != trips_at_decide && step.state != SafetyState::kFault;
    };
    if (out.modbus && !superseded()) {
      if (from_watchdog) {
        out.modbus->force_fault(fault_bits(step.faults));
      } else {
        ModbusSnapshot snap;
        snap.state = step.state;
        snap.nearest_m = step.nearest_m;
        snap.faults = fault_bits(step.faults);
        snap.awaiting_reset = step.awaiting_reset;
        snap.people = static_cast<int>(step.people.size());
        out.modbus->update(snap);
      }
    }
    if (out.mqtt && (step.transition || step.index == 0) && !superseded())
      out.mqtt->publish_state(mqtt_state_json(step));
    if ((frame || from_watchdog) && out.status_log) out.status_log->write(status_line(step));
    {
      std::lock_guard<std::mutex> lock(log_mutex);
      if (out.events) out.events->log_step(step);
    }
    if (out.mqtt && step.transition)
      out.mqtt->publish_event(
          "{\"t\": " + json_number(step.t_s) + ", \"event\": \"state\", " +
          "\"frame\": " + json_string(step.frame) +
          ", \"from\": " + json_string(std::string(to_string(step.transition->from))) +
          ", \"to\": " + json_string(std::string(to_string(step.transition->to))) +
          ", \"reason\": " + json_string(step.transition->reason) + "}");
    if (step.transition) ++summary.state_changes;
    if (!from_watchdog) last_kick_ns = steady_now_ns();
    if (options.on_step) options.on_step(step, frame);
  };

  // The processing thread's steps: the run loop's own faults (a watchdog trip not carried yet, an
  // overrun of the previous step with its outputs) join the step, then the one state machine
  // decides it and the outputs get it, all under step_mutex.
  std::optional<Fault> pending_overrun;
  auto decide_and_publish = [&](MonitorStep step, const StereoFrame* frame) {
    std::unique_lock<std::mutex> lock(step_mutex);
    // Read before the latch (the watchdog latches before it counts the trip): a trip this step
    // does not carry makes it superseded.
    const std::uint64_t trips_at_decide = trips;
    {
      std::lock_guard<std::mutex> latch(latch_mutex);
      if (watchdog_latch) step.faults.push_back(*std::exchange(watchdog_latch, std::nullopt));
    }
    if (pending_overrun && !has_fault(step.faults, FaultCode::kProcessingOverrun))
      step.faults.push_back(*pending_overrun);
    pending_overrun.reset();
    // Live, the step counts when it is decided: after a pipeline that hung, the hold time starts
    // when it is back, not when the frame went in.
    if (!recording_clock) step.t_s = std::max(step.t_s, frameless_time(0));
    step = monitor.decide(std::move(step));
    last_t = step.t_s;
    publish(step, frame, trips_at_decide, false);
    return step;
  };

  // The one handler: whatever escapes the run loop (an output that cannot be written, a failing
  // hook, an error of the capture or the watchdog thread) makes a FAULT step (run_error) that goes
  // to every output that still works, and the event "fatal"; the caller then rethrows. It waits
  // for the step lock only boundedly: the logs are left alone while another thread holds it.
  auto publish_fatal = [&](const std::exception_ptr& error) {
    const std::string what = what_of(error);
    std::unique_lock<std::mutex> lock(step_mutex, std::defer_lock);
    const bool locked = try_lock_within(lock, std::chrono::seconds(1));
    std::optional<MonitorStep> step;
    try {
      step = monitor.step_without_frame({{FaultCode::kRunError, what}}, frameless_time(0), "");
    } catch (...) {
    }
    const std::uint32_t bits =
        step ? fault_bits(step->faults) : static_cast<std::uint32_t>(FaultCode::kRunError);
    const double t = step ? step->t_s : last_t.load();
    const std::string fatal = "\"error\": " + json_string(what);
    try {
      if (out.modbus) out.modbus->force_fault(bits);
    } catch (...) {
    }
    try {
      if (out.mqtt) {
        out.mqtt->publish_state(step ? mqtt_state_json(*step)
                                     : "{\"state\": \"FAULT\", \"nearest_m\": null, \"faults\": "
                                       "[\"run_error\"], \"frame\": \"\", \"t\": null}");
        out.mqtt->publish_event("{\"t\": " + json_number(t) + ", \"event\": \"fatal\", " + fatal +
                                "}");
      }
    } catch (...) {
    }
    if (!locked) return;
    try {
      if (out.status_log && step) out.status_log->write(status_line(*step));
    } catch (...) {
    }
    std::lock_guard<std::mutex> log_lock(log_mutex);
    try {
      if (out.events && step) out.events->log_step(*step);
    } catch (...) {
    }
    try {
      if (out.events) out.events->log(t, "fatal", fatal);
    } catch (...) {
    }
  };

  LatencyHistogram processing_ms, response_ms;  // since start, constant memory
  LatencyHistogram period_processing;           // this metrics period, constant memory
  std::uint64_t period_frames = 0;
  double next_metrics_t = options.metrics_period_s;

  // The metrics event (periodic, or requested): the legacy period fields, then the snapshot.
  auto log_metrics = [&](double t, bool requested) {
    metrics.set_drops(mailbox.overwritten(), watch_source.stats(), summary.timeouts);
    metrics.set_camera(watch_source.health());
    const MetricsSnapshot m = metrics.snapshot();
    const LatencyStats s = period_processing.stats();
    const std::string fields = std::string("\"requested\": ") + (requested ? "true" : "false") +
                               ", \"period_frames\": " + std::to_string(period_frames) +
                               ", \"processing_median_ms\": " + json_number(s.median_ms, 2) +
                               ", \"processing_p99_ms\": " + json_number(s.p99_ms, 2) +
                               ", \"source_dropped\": " + std::to_string(m.source.dropped) +
                               ", \"mailbox_dropped\": " + std::to_string(m.mailbox_dropped) +
                               ", " + metrics_json_fields(m);
    log_event(t, "metrics", fields);
    if (out.mqtt) out.mqtt->publish_metrics(metrics_json(m));
  };
  auto end_metrics_period = [&](double t) {
    period_processing = LatencyHistogram();
    period_frames = 0;
    next_metrics_t = t + options.metrics_period_s;
  };

  // A step without a frame still updates the metrics (camera health, drops), the periodic
  // metrics event and the live view (the FAULT banner on the last image).
  auto frameless_outputs = [&](const MonitorStep& step) {
    metrics.record_step(step);
    metrics.set_drops(mailbox.overwritten(), watch_source.stats(), summary.timeouts);
    metrics.set_camera(watch_source.health());
    if (out.view && out.view->wants_frames()) out.view->submit(step, cv::Mat(), false, 0.0);
    if (last_t >= next_metrics_t) {
      log_metrics(last_t, false);
      end_metrics_period(last_t);
    }
  };
  // A step without a frame, decided and published; its outputs may overrun too (the next step
  // says so).
  auto frameless_step = [&](const std::vector<Fault>& faults) {
    const Stopwatch watch;
    MonitorStep frameless;
    frameless.t_s = last_t;
    frameless.faults = faults;
    const MonitorStep step = decide_and_publish(std::move(frameless), nullptr);
    frameless_outputs(step);
    const double ms = watch.elapsed_ms();
    if (ms > fault_options.max_processing_ms &&
        !has_fault(step.faults, FaultCode::kProcessingOverrun))
      pending_overrun =
          Fault{FaultCode::kProcessingOverrun, "a step without a frame: outputs " + ms_text(ms) +
                                                   " > max_processing_ms " +
                                                   json_number(fault_options.max_processing_ms, 1)};
  };

  std::thread capture, watchdog;
  std::mutex watchdog_mutex;
  std::condition_variable watchdog_wake;
  bool stop_watchdog = false;
  // Whatever ends the loop (an exception included), the capture and watchdog threads are stopped
  // and joined before they go out of scope.
  bool threads_joined = false;
  auto join_threads = [&] {
    if (threads_joined) return;
    threads_joined = true;
    stop_capture = true;
    mailbox.close();
    if (capture.joinable()) capture.join();
    {
      std::lock_guard<std::mutex> lock(watchdog_mutex);
      stop_watchdog = true;
    }
    watchdog_wake.notify_all();
    if (watchdog.joinable()) watchdog.join();
  };
  struct JoinOnExit {
    std::function<void()> join;
    ~JoinOnExit() { join(); }
  } join_on_exit{join_threads};

  try {
    watch_source.set_stats(first_source.stats());
    log_event(0, "start",
              "\"source\": " + json_string(first_source.describe()) +
                  ", \"pipeline\": " + json_string(perception.describe()));

    // Capture thread: it alone calls the source (and replaces it after a loss). An exception
    // outside the read (a failing close, stats, reopen bookkeeping) ends it and reaches the
    // handler through the processing thread.
    capture = std::thread([&] {
      try {
        FrameSource* source = &first_source;
        std::unique_ptr<FrameSource> reopened;
        SourceStats retired;         // statistics of the sources closed before
        bool source_closed = false;  // source is closed (its stats are in retired)
        // Backoff state across losses: a camera that reopens and fails again at once keeps
        // backing off; only kGoodFrames frames in a row since the last recovery start it from the
        // minimum.
        constexpr std::uint64_t kGoodFrames = 30;
        double next_delay = options.reopen_min_s;
        std::uint64_t good_frames = 0;
        while (!stop_capture) {
          FrameRead r;
          try {
            r = source->read(std::chrono::milliseconds(100));
          } catch (const std::exception& e) {
            r.status = ReadStatus::kLost;
            r.message = e.what();
          }
          watch_source.set_stats(retired + source->stats());
          if (r.status == ReadStatus::kTimeout) continue;
          if (r.status == ReadStatus::kFrame && ++good_frames >= kGoodFrames)
            next_delay = options.reopen_min_s;
          if (r.status == ReadStatus::kFrame && out.recorder) {
            try {
              out.recorder->write(r.frame);
            } catch (const std::exception&) {
              // A full disk must not stop the monitor; the recording simply ends.
            }
          }
          const bool lost = r.status == ReadStatus::kLost;
          const bool last = r.status == ReadStatus::kEnd || (lost && !options.reopen_source);
          if (lost) watch_source.lost(r.message);
          if (!mailbox.put(std::move(r), stop_capture) || last) break;
          if (!lost) continue;
          // Close the lost source first: a V4L2 device node is given back to a replugged camera
          // only once nobody holds it. Then reopen with backoff until it is back or the run stops.
          retired = retired + source->stats();
          source->close();
          source_closed = true;
          const auto lost_at = Clock::now();
          double delay = next_delay;
          for (std::uint64_t attempt = 1; !stop_capture; ++attempt) {
            sleep_unless(stop_capture, delay);
            if (stop_capture) break;
            try {
              std::unique_ptr<FrameSource> fresh = options.reopen_source();
              reopened = std::move(fresh);  // destroys the previous reopened source (closed)
              source = reopened.get();
              source_closed = false;
              watch_source.set_stats(retired + source->stats());
              watch_source.recovered();
              next_delay = std::min(2 * delay, options.reopen_max_s);
              good_frames = 0;
              watch_source.event(
                  "camera_recovered",
                  "\"attempts\": " + std::to_string(attempt) + ", \"after_s\": " +
                      json_number(std::chrono::duration<double>(Clock::now() - lost_at).count(),
                                  2) +
                      ", \"source\": " + json_string(source->describe()));
              break;
            } catch (const std::exception& e) {
              watch_source.reopen_failed();
              delay = std::min(2 * delay, options.reopen_max_s);
              if ((attempt & (attempt - 1)) == 0)  // 1, 2, 4, 8, ...: bounded log for long outages
                watch_source.event("camera_reopen_failed",
                                   "\"attempt\": " + std::to_string(attempt) +
                                       ", \"error\": " + json_string(e.what()) +
                                       ", \"next_retry_s\": " + json_number(delay, 2));
            }
          }
        }
        watch_source.set_stats(source_closed ? retired : retired + source->stats());
      } catch (...) {
        thread_error.set(std::current_exception());
      }
    });

    // Watchdog thread: the pipeline must report within watchdog_ms. A trip is a step of the one
    // state machine (FAULT, watchdog), made here at once while the processing thread may still be
    // stuck inside perception, and latched so that the processing thread's next step carries it
    // too (the hold time then counts from when the pipeline is back). If the step lock is held
    // (an output hangs), FAULT goes straight to Modbus and MQTT and the step is tried again.
    watchdog = std::thread([&] {
      const auto bit = static_cast<std::uint32_t>(FaultCode::kWatchdog);
      const std::string fault_json =
          "{\"state\": \"FAULT\", \"nearest_m\": null, \"faults\": [\"watchdog\"], \"frame\": "
          "\"\", \"t\": null}";
      try {
        const auto limit_ns = static_cast<std::int64_t>(fault_options.watchdog_ms * 1e6);
        const auto period = std::chrono::microseconds(
            std::max<long>(1000, static_cast<long>(fault_options.watchdog_ms * 250)));
        bool tripped = false, stepped = false, forced = false;
        Fault fault{FaultCode::kWatchdog, ""};
        while (true) {
          {
            std::unique_lock<std::mutex> lock(watchdog_mutex);
            if (watchdog_wake.wait_for(lock, period, [&] { return stop_watchdog; })) break;
          }
          const std::int64_t silent = steady_now_ns() - last_kick_ns.load();
          if (silent <= limit_ns) {
            tripped = false;
            continue;
          }
          if (!tripped) {
            tripped = true;
            stepped = forced = false;
            fault.detail = "pipeline silent for " + std::to_string(silent / 1000000) +
                           " ms (watchdog_ms " + json_number(fault_options.watchdog_ms, 0) + ")";
            {
              std::lock_guard<std::mutex> latch(latch_mutex);
              watchdog_latch = fault;
            }
            ++trips;  // after the latch (decide_and_publish reads them the other way round)
            metrics.set_watchdog_trips(trips);
          }
          if (stepped) continue;
          std::unique_lock<std::mutex> lock(step_mutex, std::defer_lock);
          if (try_lock_within(lock, period)) {
            std::string name;
            {
              std::lock_guard<std::mutex> n(name_mutex);
              name = in_process;
            }
            const MonitorStep step = monitor.step_without_frame({fault}, frameless_time(0), name);
            publish(step, nullptr, trips, true);
            metrics.record_step(step);
            stepped = true;
          } else if (!forced) {
            forced = true;
            if (out.mqtt) out.mqtt->publish_state(fault_json);
            if (out.modbus) out.modbus->force_fault(bit);
          }
        }
      } catch (...) {
        thread_error.set(std::current_exception());
        // FAULT at once: the processing thread, which rethrows this, may still be stuck.
        try {
          if (out.mqtt) out.mqtt->publish_state(fault_json);
        } catch (...) {
        }
        try {
          if (out.modbus) out.modbus->force_fault(bit);
        } catch (...) {
        }
      }
    });

    while (true) {
      thread_error.rethrow_if_set();
      if (options.stop && *options.stop) {
        summary.end_reason = "stopped";
        break;
      }
      if (options.max_frames && summary.frames >= options.max_frames) {
        summary.end_reason = "frame limit";
        break;
      }
      for (const auto& [event, fields] : watch_source.take_events())
        log_event(last_t, event, fields);
      if (options.metrics_request && options.metrics_request->exchange(false))
        log_metrics(last_t, true);
      // A press and release of the reset coil (modbus_server.h): logged with the client, then
      // handed to the state machine, whose own "reset" event says whether it was accepted.
      if (out.modbus)
        if (const std::optional<ResetRequest> r = out.modbus->take_reset_request()) {
          log_event(last_t, "reset_request",
                    "\"source\": \"modbus\", \"client\": " + json_string(r->client_address) +
                        ", \"client_port\": " + std::to_string(r->client_port) +
                        ", \"press_ms\": " + json_number(r->press_ms, 0));
          monitor.request_reset();
        }
      // Background re-learning on command (Modbus coil 9, MQTT <prefix>/command, a signal): logged
      // with who asked, then handed to the monitor, whose step says whether it started.
      {
        std::vector<std::string> asked;
        if (out.modbus)
          if (const std::optional<ResetRequest> r = out.modbus->take_relearn_request())
            asked.push_back("modbus " + r->client_address + ":" + std::to_string(r->client_port));
        if (out.mqtt && out.mqtt->take_relearn_request()) asked.push_back("mqtt");
        if (options.relearn_request && options.relearn_request->exchange(false))
          asked.push_back("signal");
        for (const std::string& source : asked) {
          log_event(last_t, "background_relearn",
                    "\"status\": \"requested\", \"source\": " + json_string(source));
          monitor.request_relearn(source);
        }
      }
      std::optional<FrameRead> item = mailbox.take(deadline);
      if (!item) {
        ++summary.timeouts;
        last_t = frameless_time(fault_options.frame_deadline_ms / 1000.0);
        const CameraHealth camera = watch_source.health();
        const Fault fault =
            camera.lost ? Fault{FaultCode::kCameraLost, camera.reason + " (reopening, " +
                                                            std::to_string(camera.reopen_failures) +
                                                            " failed attempts)"}
                        : Fault{FaultCode::kFrameStale,
                                "no frame for " + std::to_string(deadline.count()) + " ms"};
        frameless_step({fault});
        continue;
      }
      if (item->status == ReadStatus::kEnd) {
        summary.end_reason = "end of replay";
        break;
      }
      if (item->status == ReadStatus::kLost) {
        ++summary.camera_losses;
        last_t = frameless_time(0);
        log_event(last_t, "camera_lost",
                  "\"reason\": " + json_string(item->message) +
                      ", \"reopen\": " + (options.reopen_source ? "true" : "false"));
        frameless_step({{FaultCode::kCameraLost, item->message}});
        if (options.reopen_source) continue;
        summary.camera_lost = true;
        summary.end_reason = "camera lost: " + item->message;
        break;
      }
      const StereoFrame& frame = item->frame;
      Stopwatch watch;
      FrameTiming timing;
      timing.capture_to_processing_ms =
          static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6;
      const double t = monitor_time(&frame);
      recording_clock = frame.recording_time_s.has_value();
      last_t = t;
      {
        std::lock_guard<std::mutex> n(name_mutex);
        in_process = frame.name;
      }
      const SearchPlan plan = monitor.plan_search(t);
      std::optional<PerceptionResult> result;
      std::string error;
      try {
        result = perception.process(frame, plan);
      } catch (const std::exception& e) {
        error = e.what();
      }
      const double perception_ms = watch.elapsed_ms();
      MonitorStep assessed =
          monitor.assess(frame, result ? &*result : nullptr, error, steady_now_ns(), t);
      const double ms = watch.elapsed_ms();  // perception + monitor
      // The response-time budget covers the whole step, whatever the pipeline reports: perception
      // and the monitor's judgement here, the outputs at the next step.
      if (ms > fault_options.max_processing_ms &&
          !has_fault(assessed.faults, FaultCode::kProcessingOverrun))
        assessed.faults.push_back({FaultCode::kProcessingOverrun,
                                   "processing " + ms_text(ms) + " (perception " +
                                       ms_text(perception_ms) + ", monitor " +
                                       ms_text(ms - perception_ms) + ") > max_processing_ms " +
                                       json_number(fault_options.max_processing_ms, 1)});
      thread_error.rethrow_if_set();  // the watchdog failed while perception ran
      Stopwatch outputs_watch;
      const MonitorStep step = decide_and_publish(std::move(assessed), &frame);
      if (step.relearn) {
        std::string detail = step.relearn->detail;
        if (step.learned_background && !options.background_path.empty()) {
          try {
            write_background(*step.learned_background, options.background_path);
            detail += "; written to " + options.background_path.string();
          } catch (const Error& e) {
            detail += std::string("; not written: ") + e.what();  // in memory, lost at restart
          }
        }
        log_event(step.t_s, "background_relearn",
                  "\"status\": " + json_string(step.relearn->status) + ", \"source\": " +
                      json_string(step.relearn->source) + ", \"detail\": " + json_string(detail));
      }
      timing.outputs_ms = outputs_watch.elapsed_ms();
      timing.response_ms = static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6;
      timing.processing_ms = ms;
      timing.monitor_ms = step.monitor_ms;
      if (result) {
        timing.perception_ms = result->time_ms;
        timing.stages = result->stage_ms;
      }
      metrics.record_frame(step, timing);
      if (out.view && out.view->wants_frames()) {
        const bool rectified = result && !result->left_rectified.empty();
        out.view->submit(step, rectified ? result->left_rectified : frame.left, rectified,
                         timing.response_ms);
      }
      response_ms.add(timing.response_ms);
      processing_ms.add(ms);
      period_processing.add(ms);
      ++period_frames;
      ++summary.frames;
      const double total_ms = watch.elapsed_ms();
      if (total_ms > fault_options.max_processing_ms &&
          !has_fault(step.faults, FaultCode::kProcessingOverrun))
        pending_overrun =
            Fault{FaultCode::kProcessingOverrun,
                  "frame " + step.frame + ": " + ms_text(total_ms) + " with its outputs (outputs " +
                      ms_text(total_ms - ms) + ") > max_processing_ms " +
                      json_number(fault_options.max_processing_ms, 1)};
      if (step.t_s >= next_metrics_t) {
        log_metrics(step.t_s, false);
        end_metrics_period(step.t_s);
      }
    }
    join_threads();
    thread_error.rethrow_if_set();
    for (const auto& [event, fields] : watch_source.take_events()) log_event(last_t, event, fields);

    summary.mailbox_dropped = mailbox.overwritten();
    summary.source = watch_source.stats();
    summary.camera_recoveries = watch_source.health().recoveries;
    summary.final_state = monitor.state();
    summary.watchdog_trips = trips;
    summary.processing = processing_ms.stats();
    summary.response = response_ms.stats();
    summary.wall_s = wall.elapsed_ms() / 1000.0;
    metrics.set_drops(summary.mailbox_dropped, summary.source, summary.timeouts);
    metrics.set_camera(watch_source.health());
    log_event(last_t, "stop",
              "\"reason\": " + json_string(summary.end_reason) +
                  ", \"frames\": " + std::to_string(summary.frames) +
                  ", \"source_dropped\": " + std::to_string(summary.source.dropped) +
                  ", \"mailbox_dropped\": " + std::to_string(summary.mailbox_dropped) +
                  ", \"camera_losses\": " + std::to_string(summary.camera_losses) +
                  ", \"camera_recoveries\": " + std::to_string(summary.camera_recoveries) +
                  ", \"processing_median_ms\": " + json_number(summary.processing.median_ms, 2) +
                  ", \"processing_p99_ms\": " + json_number(summary.processing.p99_ms, 2));
  } catch (...) {
    publish_fatal(std::current_exception());
    throw;
  }
  return summary;
}

}  // namespace headloc
