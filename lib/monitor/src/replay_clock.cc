#include "headloc/monitor/replay_clock.h"

#include <algorithm>
#include <cmath>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/stats.h"

namespace headloc {

ReplayClock::ReplayClock(double budget_ms, const FaultOptions& faults)
    : budget_ms_(budget_ms), faults_(faults) {
  require_option(std::isfinite(budget_ms) && budget_ms > 0 && budget_ms <= 60000,
                 "--replay-budget-ms", fixed(budget_ms, 3),
                 "a per-frame processing time in (0, 60000] ms");
  faults_.validate();
}

ReplayClock::FrameTimes ReplayClock::frame(double recording_s) {
  FrameTimes out;
  const double deadline_s = faults_.frame_deadline_ms / 1000.0;
  const double budget_s = budget_ms_ / 1000.0;
  if (last_step_s_) {
    // A live monitor waits frame_deadline_ms after its last step, then steps without a frame
    // (frame_stale), and waits again: steps at last + k * deadline while the frame is not there.
    const double last = *last_step_s_;
    const double gap = recording_s - last;
    if (gap > deadline_s) {
      const auto n = static_cast<std::size_t>(std::ceil(gap / deadline_s)) - 1;
      const auto at = [&](std::size_t k) { return last + static_cast<double>(k) * deadline_s; };
      for (std::size_t k = 1; k <= std::min(n, kMaxStaleSteps - 1); ++k)
        out.stale_steps_s.push_back(at(k));
      if (n >= kMaxStaleSteps) out.stale_steps_s.push_back(at(n));  // the last one: the hold time
      if (!out.stale_steps_s.empty()) last_step_s_ = out.stale_steps_s.back();
    }
  }
  out.start_s = std::max(recording_s, done_s_);
  out.judged_s = out.start_s + budget_s;
  const double since = last_step_s_ ? *last_step_s_ : out.start_s;
  out.silent_ms = (out.judged_s - since) * 1000.0;
  if (out.silent_ms > faults_.watchdog_ms)
    out.watchdog_trip_s = since + faults_.watchdog_ms / 1000.0;
  done_s_ = out.judged_s;
  last_step_s_ = out.judged_s;
  return out;
}

std::vector<Fault> ReplayClock::faults(const FrameTimes& times) const {
  std::vector<Fault> out;
  if (budget_ms_ > faults_.max_processing_ms)
    out.push_back({FaultCode::kProcessingOverrun,
                   "processing " + fixed(budget_ms_, 1) +
                       " ms (the declared replay budget, replay clock) > max_processing_ms " +
                       fixed(faults_.max_processing_ms, 1)});
  if (times.watchdog_trip_s) out.push_back(watchdog_fault(times));
  return out;
}

Fault ReplayClock::watchdog_fault(const FrameTimes& times) const {
  return {FaultCode::kWatchdog, "pipeline silent for " + fixed(times.silent_ms, 0) +
                                    " ms on the replay clock (watchdog_ms " +
                                    fixed(faults_.watchdog_ms, 0) + ")"};
}

Fault ReplayClock::stale_fault() const {
  return {FaultCode::kFrameStale, "no frame for " + fixed(faults_.frame_deadline_ms, 0) +
                                      " ms of the replay's time (a gap in the recording)"};
}

std::int64_t ReplayClock::to_ns(double seconds) {
  return static_cast<std::int64_t>(std::llround(seconds * 1e9));
}

double replay_frame_period_s(const std::vector<std::optional<std::int64_t>>& t_left_ns,
                             double nominal_fps) {
  std::vector<double> gaps;
  for (std::size_t i = 1; i < t_left_ns.size(); ++i)
    if (t_left_ns[i] && t_left_ns[i - 1] && *t_left_ns[i] > *t_left_ns[i - 1])
      gaps.push_back(static_cast<double>(*t_left_ns[i] - *t_left_ns[i - 1]) * 1e-9);
  if (gaps.empty()) return 1.0 / nominal_fps;
  return median(gaps);
}

}  // namespace headloc
