#include "headloc/monitor/runner.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <limits>
#include <mutex>
#include <thread>

#include "headloc/core/error.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

using Clock = std::chrono::steady_clock;

// One-slot mailbox between capture and processing.
class Mailbox {
 public:
  explicit Mailbox(bool lossless) : lossless_(lossless) {}

  // Returns false if closed.
  bool put(FrameRead item, const std::atomic<bool>& stop) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (lossless_)
      while (full_ && !closed_ && !stop) not_full_.wait_for(lock, std::chrono::milliseconds(50));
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

double percentile(std::vector<double>& v, double q) {
  if (v.empty()) return 0;
  const auto k = static_cast<std::size_t>(std::min<double>(
      static_cast<double>(v.size() - 1), std::ceil(q * static_cast<double>(v.size())) - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

LatencyStats latency_stats(std::vector<double> v) {
  LatencyStats s;
  if (v.empty()) return s;
  s.max_ms = *std::max_element(v.begin(), v.end());
  s.median_ms = percentile(v, 0.5);
  s.p99_ms = percentile(v, 0.99);
  return s;
}

std::string mqtt_state_json(const MonitorStep& step) {
  return "{\"state\": " + json_string(std::string(to_string(step.state))) +
         ", \"nearest_m\": " + (step.nearest_m ? json_number(*step.nearest_m) : "null") +
         ", \"faults\": " + json_faults(step.faults) + ", \"frame\": " + json_string(step.frame) +
         ", \"t\": " + json_number(step.t_s) + "}";
}

RunSummary run_monitor(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
                       const MonitorOutputs& out, const RunOptions& options) {
  require_option(options.metrics_period_s > 0, "metrics_period_s",
                 std::to_string(options.metrics_period_s), "> 0 seconds");
  RunSummary summary;
  const Stopwatch wall;
  const FaultOptions& fault_options = monitor.config().faults;
  const auto deadline =
      std::chrono::milliseconds(static_cast<long>(std::ceil(fault_options.frame_deadline_ms)));
  std::atomic<bool> stop_capture{false};
  Mailbox mailbox(options.lossless);
  std::mutex log_mutex;  // the event log is shared with the watchdog

  auto log_event = [&](double t, const std::string& event, const std::string& fields) {
    std::lock_guard<std::mutex> lock(log_mutex);
    if (out.events) out.events->log(t, event, fields);
    if (out.mqtt)
      out.mqtt->publish_event("{\"t\": " + json_number(t) + ", \"event\": " + json_string(event) +
                              (fields.empty() ? "" : ", " + fields) + "}");
  };
  log_event(0, "start",
            "\"source\": " + json_string(source.describe()) +
                ", \"pipeline\": " + json_string(perception.describe()));

  // Capture thread.
  std::thread capture([&] {
    while (!stop_capture) {
      FrameRead r;
      try {
        r = source.read(std::chrono::milliseconds(100));
      } catch (const std::exception& e) {
        r.status = ReadStatus::kLost;
        r.message = e.what();
      }
      if (r.status == ReadStatus::kTimeout) continue;
      if (r.status == ReadStatus::kFrame && out.recorder) {
        try {
          out.recorder->write(r.frame);
        } catch (const std::exception&) {
          // A full disk must not stop the monitor; the recording simply ends.
        }
      }
      const bool last = r.status != ReadStatus::kFrame;
      if (!mailbox.put(std::move(r), stop_capture) || last) break;
    }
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

  std::vector<double> processing_ms, response_ms;
  std::vector<double> period_processing;
  std::uint64_t period_frames = 0;
  double last_t = 0;
  double next_metrics_t = options.metrics_period_s;
  const auto start = Clock::now();
  auto monitor_time = [&](const StereoFrame* f) {
    if (f && f->recording_time_s) return *f->recording_time_s;
    if (f) return std::chrono::duration<double>(Clock::now() - start).count();
    return last_t;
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
      if (out.events) {
        const std::size_t before = out.events->lines();
        out.events->log_step(step);
        (void)before;
      }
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

  while (true) {
    if (options.stop && *options.stop) {
      summary.end_reason = "stopped";
      break;
    }
    if (options.max_frames && summary.frames >= options.max_frames) {
      summary.end_reason = "frame limit";
      break;
    }
    if (out.modbus && out.modbus->take_reset_request()) monitor.request_reset();
    std::optional<FrameRead> item = mailbox.take(deadline);
    if (!item) {
      ++summary.timeouts;
      last_t += fault_options.frame_deadline_ms / 1000.0;
      const MonitorStep step = monitor.step_without_frame(
          {{FaultCode::kFrameStale, "no frame for " + std::to_string(deadline.count()) + " ms"}},
          last_t, "");
      publish(step, nullptr);
      continue;
    }
    if (item->status == ReadStatus::kEnd) {
      summary.end_reason = "end of replay";
      break;
    }
    if (item->status == ReadStatus::kLost) {
      summary.camera_lost = true;
      summary.end_reason = "camera lost: " + item->message;
      const MonitorStep step =
          monitor.step_without_frame({{FaultCode::kCameraLost, item->message}}, last_t, "");
      publish(step, nullptr);
      break;
    }
    const StereoFrame& frame = item->frame;
    Stopwatch watch;
    const double t = monitor_time(&frame);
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
    publish(step, &frame);
    response_ms.push_back(static_cast<double>(steady_now_ns() - frame.t_left_ns) * 1e-6);
    processing_ms.push_back(ms);
    period_processing.push_back(ms);
    ++period_frames;
    ++summary.frames;
    if (t >= next_metrics_t) {
      const LatencyStats s = latency_stats(period_processing);
      const SourceStats src = source.stats();
      log_event(t, "metrics",
                "\"frames\": " + std::to_string(summary.frames) +
                    ", \"period_frames\": " + std::to_string(period_frames) + ", \"fps\": " +
                    json_number(static_cast<double>(period_frames) / options.metrics_period_s, 1) +
                    ", \"processing_median_ms\": " + json_number(s.median_ms, 2) +
                    ", \"processing_p99_ms\": " + json_number(s.p99_ms, 2) +
                    ", \"response_max_ms\": " + json_number(latency_stats(response_ms).max_ms, 2) +
                    ", \"source_dropped\": " + std::to_string(src.dropped) +
                    ", \"mailbox_dropped\": " + std::to_string(mailbox.overwritten()));
      period_processing.clear();
      period_frames = 0;
      next_metrics_t = t + options.metrics_period_s;
    }
  }
  stop_capture = true;
  mailbox.close();
  capture.join();
  {
    std::lock_guard<std::mutex> lock(watchdog_mutex);
    stop_watchdog = true;
  }
  watchdog_wake.notify_all();
  watchdog.join();

  summary.mailbox_dropped = mailbox.overwritten();
  summary.source = source.stats();
  summary.final_state = monitor.state();
  summary.watchdog_trips = trips;
  summary.processing = latency_stats(processing_ms);
  summary.response = latency_stats(response_ms);
  summary.wall_s = wall.elapsed_ms() / 1000.0;
  log_event(last_t, "stop",
            "\"reason\": " + json_string(summary.end_reason) +
                ", \"frames\": " + std::to_string(summary.frames) +
                ", \"source_dropped\": " + std::to_string(summary.source.dropped) +
                ", \"mailbox_dropped\": " + std::to_string(summary.mailbox_dropped) +
                ", \"processing_median_ms\": " + json_number(summary.processing.median_ms, 2) +
                ", \"processing_p99_ms\": " + json_number(summary.processing.p99_ms, 2));
  return summary;
}

}  // namespace headloc
