#include "headloc/monitor/runner.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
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

// Sleeps up to seconds, waking early when stop is set.
void sleep_unless(const std::atomic<bool>& stop, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  while (!stop && Clock::now() < end)
    std::this_thread::sleep_for(
        std::min<Clock::duration>(std::chrono::milliseconds(20),
                                  std::chrono::duration_cast<Clock::duration>(end - Clock::now())));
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
  std::mutex log_mutex;  // the event log is shared with the watchdog
  RunMetrics own_metrics;
  RunMetrics& metrics = out.metrics ? *out.metrics : own_metrics;
  SourceWatch watch_source;
  watch_source.set_stats(first_source.stats());

  auto log_event = [&](double t, const std::string& event, const std::string& fields) {
    std::lock_guard<std::mutex> lock(log_mutex);
    if (out.events) out.events->log(t, event, fields);
    if (out.mqtt)
      out.mqtt->publish_event("{\"t\": " + json_number(t) + ", \"event\": " + json_string(event) +
                              (fields.empty() ? "" : ", " + fields) + "}");
  };
  log_event(0, "start",
            "\"source\": " + json_string(first_source.describe()) +
                ", \"pipeline\": " + json_string(perception.describe()));

  // Capture thread: it alone calls the source (and replaces it after a loss).
  std::thread capture([&] {
    FrameSource* source = &first_source;
    std::unique_ptr<FrameSource> reopened;
    SourceStats retired;         // statistics of the sources closed before
    bool source_closed = false;  // source is closed (its stats are in retired)
    // Backoff state across losses: a camera that reopens and fails again at once keeps backing
    // off; only kGoodFrames frames in a row since the last recovery start it from the minimum.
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
      // Close the lost source first: a V4L2 device node is given back to a replugged camera only
      // once nobody holds it. Then reopen with backoff until it is back or the run stops.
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
                  json_number(std::chrono::duration<double>(Clock::now() - lost_at).count(), 2) +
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
  });

  // Watchdog thread: the pipeline must report within watchdog_ms.
  std::atomic<std::int64_t> last_kick_ns{steady_now_ns()};
  std::mutex watchdog_mutex;
  std::condition_variable watchdog_wake;
  bool stop_watchdog = false;
  std::atomic<std::uint64_t> trips{0};
  std::thread watchdog([&] {
    const auto limit_ns = static_cast<std::int64_t>(fault_options.watchdog_ms * 1e6);
    const auto period = std::chrono::microseconds(
        std::max<long>(1000, static_cast<long>(fault_options.watchdog_ms * 250)));
    bool tripped = false;
    while (true) {
      {
        std::unique_lock<std::mutex> lock(watchdog_mutex);
        if (watchdog_wake.wait_for(lock, period, [&] { return stop_watchdog; })) break;
      }
      const std::int64_t silent = steady_now_ns() - last_kick_ns.load();
      if (silent > limit_ns && !tripped) {
        tripped = true;
        ++trips;
        metrics.set_watchdog_trips(trips);
        const auto bit = static_cast<std::uint32_t>(FaultCode::kWatchdog);
        if (out.modbus) out.modbus->force_fault(bit);
        if (out.mqtt)
          out.mqtt->publish_state(
              "{\"state\": \"FAULT\", \"nearest_m\": null, \"faults\": "
              "[\"watchdog\"], \"frame\": \"\", \"t\": null}");
        log_event(std::numeric_limits<double>::quiet_NaN(), "fault",  // t: null (other thread)
                  "\"code\": \"watchdog\", \"detail\": \"pipeline silent for " +
                      std::to_string(silent / 1000000) + " ms\", \"active\": true");
      } else if (silent <= limit_ns) {
        tripped = false;
      }
    }
  });

  LatencyHistogram processing_ms, response_ms;  // since start, constant memory
  std::vector<double> period_processing;
  std::uint64_t period_frames = 0;
  double last_t = 0;
  double next_metrics_t = options.metrics_period_s;
  const auto start = Clock::now();
  bool recording_clock = false;  // the last frame carried its recording time (a replay)
  auto monitor_time = [&](const StereoFrame* f) {
    if (f && f->recording_time_s) return *f->recording_time_s;
    if (f) return std::chrono::duration<double>(Clock::now() - start).count();
    return last_t;
  };
  // Monitor time of a step without a frame, deadline_s after the last step. Live, it is never
  // behind the clock: the waits take longer than their deadline, and a lagging clock would make
  // the first frame after an outage look as if the hold time had long passed.
  auto frameless_time = [&](double deadline_s) {
    const double t = last_t + deadline_s;
    if (recording_clock) return t;
    return std::max(t, std::chrono::duration<double>(Clock::now() - start).count());
  };

  auto publish = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (out.modbus) {
      ModbusSnapshot snap;
      snap.state = step.state;
      snap.nearest_m = step.nearest_m;
      snap.faults = fault_bits(step.faults);
      snap.awaiting_reset = false;
      snap.people = static_cast<int>(step.people.size());
      out.modbus->update(snap);
    }
    if (out.mqtt && (step.transition || step.index == 0))
      out.mqtt->publish_state(mqtt_state_json(step));
    if (frame && out.status_log) out.status_log->write(status_line(step));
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
    last_kick_ns = steady_now_ns();
    if (options.on_step) options.on_step(step, frame);
  };

  // The metrics event (periodic, or requested): the legacy period fields, then the snapshot.
  auto log_metrics = [&](double t, bool requested) {
    metrics.set_drops(mailbox.overwritten(), watch_source.stats(), summary.timeouts);
    metrics.set_camera(watch_source.health());
    const MetricsSnapshot m = metrics.snapshot();
    const LatencyStats s = latency_stats(period_processing);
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

  // A step without a frame still updates the metrics (camera health, drops), the periodic
  // metrics event and the live view (the FAULT banner on the last image).
  auto frameless_outputs = [&](const MonitorStep& step) {
    metrics.record_step(step);
    metrics.set_drops(mailbox.overwritten(), watch_source.stats(), summary.timeouts);
    metrics.set_camera(watch_source.health());
    if (out.view && out.view->wants_frames()) out.view->submit(step, cv::Mat(), false, 0.0);
    if (last_t >= next_metrics_t) {
      log_metrics(last_t, false);
      period_processing.clear();
      period_frames = 0;
      next_metrics_t = last_t + options.metrics_period_s;
    }
  };

  // Whatever ends the loop (an exception included), the capture and watchdog threads are stopped
  // and joined before they go out of scope.
  bool threads_joined = false;
  auto join_threads = [&] {
    if (threads_joined) return;
    threads_joined = true;
    stop_capture = true;
    mailbox.close();
    capture.join();
    {
      std::lock_guard<std::mutex> lock(watchdog_mutex);
      stop_watchdog = true;
    }
    watchdog_wake.notify_all();
    watchdog.join();
  };
  struct JoinOnExit {
    std::function<void()> join;
    ~JoinOnExit() { join(); }
  } join_on_exit{join_threads};

  while (true) {
    if (options.stop && *options.stop) {
      summary.end_reason = "stopped";
      break;
    }
    if (options.max_frames && summary.frames >= options.max_frames) {
      summary.end_reason = "frame limit";
      break;
    }
    for (const auto& [event, fields] : watch_source.take_events()) log_event(last_t, event, fields);
    if (options.metrics_request && options.metrics_request->exchange(false))
      log_metrics(last_t, true);
    if (out.modbus && out.modbus->take_reset_request()) monitor.request_reset();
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
      const MonitorStep step = monitor.step_without_frame({fault}, last_t, "");
      publish(step, nullptr);
      frameless_outputs(step);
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
      const MonitorStep step =
          monitor.step_without_frame({{FaultCode::kCameraLost, item->message}}, last_t, "");
      publish(step, nullptr);
      frameless_outputs(step);
      if (options.reopen_source) continue;
      summary.camera_lost = true;
      summary.end_reason = "camera lost: " + item->message;
      break;
    }
    const StereoFrame& frame = item->frame;
    Stopwatch watch;
    FrameTiming timing;
    timing.capture_to_processing_ms = static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6;
    const double t = monitor_time(&frame);
    recording_clock = frame.recording_time_s.has_value();
    last_t = t;
    const SearchPlan plan = monitor.plan_search(t);
    std::optional<PerceptionResult> result;
    std::string error;
    try {
      result = perception.process(frame, plan);
    } catch (const std::exception& e) {
      error = e.what();
    }
    const MonitorStep step =
        monitor.step(frame, result ? &*result : nullptr, error, steady_now_ns(), t);
    const double ms = watch.elapsed_ms();
    Stopwatch outputs_watch;
    publish(step, &frame);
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
    period_processing.push_back(ms);
    ++period_frames;
    ++summary.frames;
    if (t >= next_metrics_t) {
      log_metrics(t, false);
      period_processing.clear();
      period_frames = 0;
      next_metrics_t = t + options.metrics_period_s;
    }
  }
  join_threads();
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
  return summary;
}

}  // namespace headloc
