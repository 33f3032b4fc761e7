#include "headloc/monitor/metrics.h"

#include <algorithm>
#include <cmath>

#include "headloc/core/stats.h"
#include "headloc/monitor/event_log.h"

namespace headloc {

namespace {

using Json = nlohmann::ordered_json;

Json stats_json(const LatencyStats& s) {
  return Json{{"median", round_to(s.median_ms, 2)},
              {"p99", round_to(s.p99_ms, 2)},
              {"max", round_to(s.max_ms, 2)}};
}

}  // namespace

LatencyStats latency_stats(std::vector<double> v) {
  LatencyStats s;
  if (v.empty()) return s;
  s.max_ms = *std::max_element(v.begin(), v.end());
  s.median_ms = percentile(v, 0.5, Percentile::kNearestRank);
  s.p99_ms = percentile(v, 0.99, Percentile::kNearestRank);
  return s;
}

void LatencyHistogram::add(double ms) {
  if (!(ms >= 0)) ms = 0;  // NaN and clock steps backwards count as 0
  const double bin = std::floor(ms / kBinMs);
  ++bins_[static_cast<std::size_t>(std::min(bin, static_cast<double>(kBins - 1)))];
  ++count_;
  max_ms_ = std::max(max_ms_, ms);
}

LatencyStats LatencyHistogram::stats() const {
  LatencyStats s;
  if (count_ == 0) return s;
  s.max_ms = max_ms_;
  // Nearest rank, as latency_stats: the value at sorted index ceil(q n) - 1.
  const auto at_rank = [&](double q) {
    const std::uint64_t rank = static_cast<std::uint64_t>(
        std::min(static_cast<double>(count_ - 1), std::ceil(q * static_cast<double>(count_)) - 1));
    std::uint64_t seen = 0;
    for (int b = 0; b < kBins; ++b) {
      seen += bins_[static_cast<std::size_t>(b)];
      if (seen > rank) return b == kBins - 1 ? max_ms_ : std::min((b + 1) * kBinMs, max_ms_);
    }
    return max_ms_;
  };
  s.median_ms = at_rank(0.5);
  s.p99_ms = at_rank(0.99);
  return s;
}

LatencyWindow::LatencyWindow(std::size_t capacity) : capacity_(std::max<std::size_t>(1, capacity)) {
  values_.reserve(capacity_);
}

void LatencyWindow::add(double ms) {
  if (values_.size() < capacity_) {
    values_.push_back(ms);
  } else {
    values_[next_] = ms;
    next_ = (next_ + 1) % capacity_;
  }
}

LatencyStats LatencyWindow::stats() const { return latency_stats(values_); }

RunMetrics::RunMetrics(std::size_t window_frames)
    : window_(std::max<std::size_t>(2, window_frames)), start_ns_(steady_now_ns()) {
  for (const char* name :
       {"capture_to_processing", "perception", "monitor", "outputs", "processing", "response"})
    windows_.emplace_back(name, LatencyWindow(window_));
}

LatencyWindow& RunMetrics::window(const std::string& name) {
  for (auto& [n, w] : windows_)
    if (n == name) return w;
  // A pipeline stage seen for the first time goes before "perception" (its parts first).
  const auto at = std::find_if(windows_.begin(), windows_.end(),
                               [](const auto& e) { return e.first == "perception"; });
  return windows_.insert(at, {name, LatencyWindow(window_)})->second;
}

void RunMetrics::record_frame(const MonitorStep& step, const FrameTiming& t) {
  const std::int64_t now = steady_now_ns();
  std::lock_guard<std::mutex> lock(mutex_);
  ++last_.frames;
  last_.state = step.state;
  last_.nearest_m = step.nearest_m;
  last_.faults = step.faults;
  last_.frame = step.frame;
  if (step.separation) {
    last_.separation = step.separation;
    if (!step.separation->robot.reported) ++last_.robot_speed_unreported_frames;
  }
  window("capture_to_processing").add(t.capture_to_processing_ms);
  for (const auto& [name, ms] : t.stages) window(name).add(ms);
  window("perception").add(t.perception_ms);
  window("monitor").add(t.monitor_ms);
  window("outputs").add(t.outputs_ms);
  window("processing").add(t.processing_ms);
  window("response").add(t.response_ms);
  last_.response_max_ms = std::max(last_.response_max_ms, t.response_ms);
  if (frame_ns_.size() < window_) {
    frame_ns_.push_back(now);
  } else {
    frame_ns_[next_frame_] = now;
    next_frame_ = (next_frame_ + 1) % window_;
  }
}

void RunMetrics::record_step(const MonitorStep& step) {
  std::lock_guard<std::mutex> lock(mutex_);
  last_.state = step.state;
  last_.nearest_m = step.nearest_m;
  last_.faults = step.faults;
  last_.frame = step.frame;
}

void RunMetrics::set_drops(std::uint64_t mailbox_dropped, const SourceStats& source,
                           std::uint64_t timeouts) {
  std::lock_guard<std::mutex> lock(mutex_);
  last_.mailbox_dropped = mailbox_dropped;
  last_.source = source;
  last_.timeouts = timeouts;
}

void RunMetrics::set_watchdog_trips(std::uint64_t trips) {
  std::lock_guard<std::mutex> lock(mutex_);
  last_.watchdog_trips = trips;
}

void RunMetrics::set_camera(const CameraHealth& camera) {
  std::lock_guard<std::mutex> lock(mutex_);
  last_.camera = camera;
}

MetricsSnapshot RunMetrics::snapshot() const {
  const std::int64_t now = steady_now_ns();
  // Only copies under the lock (the frame loop's record_frame waits on it); the statistics
  // (sorting every window) are computed after it is released.
  MetricsSnapshot m;
  std::vector<std::pair<std::string, LatencyWindow>> windows;
  std::vector<std::int64_t> frame_ns;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    m = last_;
    windows = windows_;
    frame_ns = frame_ns_;
  }
  m.uptime_s = static_cast<double>(now - start_ns_) * 1e-9;
  for (const auto& [name, w] : windows) m.latency.emplace_back(name, w.stats());
  m.window_frames = frame_ns.size();
  if (frame_ns.size() >= 2) {
    const auto [lo, hi] = std::minmax_element(frame_ns.begin(), frame_ns.end());
    const double span_s = static_cast<double>(*hi - *lo) * 1e-9;
    if (span_s > 0) m.fps = static_cast<double>(frame_ns.size() - 1) / span_s;
  }
  return m;
}

Json metrics_json_object(const MetricsSnapshot& m) {
  Json latency = Json::object();
  for (const auto& [name, s] : m.latency) latency[name] = stats_json(s);
  Json j{{"uptime_s", round_to(m.uptime_s, 1)},
         {"frames", m.frames},
         {"fps", round_to(m.fps, 1)},
         {"state", std::string(to_string(m.state))},
         {"nearest_m", json_of(m.nearest_m)},
         {"faults", json_of(m.faults)},
         {"frame", m.frame},
         {"window_frames", m.window_frames},
         {"latency_ms", std::move(latency)},
         {"response_max_ms", round_to(m.response_max_ms, 2)},
         {"drops",
          {{"mailbox", m.mailbox_dropped},
           {"source", m.source.dropped},
           {"unpaired", m.source.unpaired},
           {"driver", m.source.driver_dropped}}},
         {"timeouts", m.timeouts},
         {"watchdog_trips", m.watchdog_trips},
         {"camera",
          {{"lost", m.camera.lost},
           {"losses", m.camera.losses},
           {"recoveries", m.camera.recoveries},
           {"reopen_failures", m.camera.reopen_failures},
           {"reason", m.camera.reason}}}};
  if (m.separation) {
    Json sep = json_of(*m.separation);
    sep["v_r_unreported_frames"] = m.robot_speed_unreported_frames;
    j["separation"] = std::move(sep);
  }
  return j;
}

std::string metrics_json(const MetricsSnapshot& m) { return json_text(metrics_json_object(m)); }

}  // namespace headloc
