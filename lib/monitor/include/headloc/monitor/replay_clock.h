// The replay clock of `--replay-rate max` (issue 12, item 5): the time-based faults judged on the
// replay's own time and a declared per-frame processing budget, never on the wall clock, so that
// one replay gives a byte-identical status log on a fast or a loaded machine.
//
// The model is a machine that processes every frame in exactly budget_ms behind a lossless queue:
//  - frame i arrives at its recording time r_i (StereoFrame::recording_time_s) and is processed
//    from start_i = max(r_i, done_{i-1}) to done_i = start_i + budget; it is judged at done_i, so
//    its age is done_i - (its older camera's capture time on the replay clock);
//  - processing_overrun when budget_ms > max_processing_ms (then on every frame);
//  - frame_stale for a gap in the recording: as a live monitor waits frame_deadline_ms after its
//    last step and then makes a frameless stale step, the replay clock places frameless steps at
//    last + k * frame_deadline_ms before a frame that comes later than that;
//  - watchdog when the pipeline is silent (from the last step to done_i) longer than watchdog_ms.
// Live cameras and `--replay-rate FPS` keep the wall clock (run_monitor without replay_clock).
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "headloc/monitor/faults.h"

namespace headloc {

class ReplayClock {
 public:
  // budget_ms: the declared processing time of one frame, ms, (0, 60000]. Throws OptionError.
  ReplayClock(double budget_ms, const FaultOptions& faults);

  struct FrameTimes {
    // Frameless frame_stale steps due before this frame (a gap in the recording), replay seconds,
    // increasing. At most kMaxStaleSteps: a longer gap keeps the first ones and the last one,
    // which is what the hold time counts from.
    std::vector<double> stale_steps_s;
    double start_s = 0;    // processing starts
    double judged_s = 0;   // processing ends: the frame is judged and published
    double silent_ms = 0;  // the pipeline's silence before this frame's step (watchdog)
    // Set when silent_ms > watchdog_ms: the watchdog's own step comes first (replay seconds).
    std::optional<double> watchdog_trip_s;
  };
  // The next frame, recorded at recording_s (never earlier than the previous one's).
  FrameTimes frame(double recording_s);

  // The faults the replay clock finds in a frame (processing_overrun, watchdog), details naming
  // the replay clock. Frame age and skew are judged by FrameFaultDetector with judged_ns().
  std::vector<Fault> faults(const FrameTimes& times) const;
  // The watchdog's fault of a frame whose watchdog_trip_s is set.
  Fault watchdog_fault(const FrameTimes& times) const;
  // The stale step's fault.
  Fault stale_fault() const;

  // Nanoseconds on the replay clock (for FrameFaultDetector's frame age check).
  static std::int64_t to_ns(double seconds);

  double budget_ms() const { return budget_ms_; }
  static constexpr std::size_t kMaxStaleSteps = 1000;

 private:
  double budget_ms_;
  FaultOptions faults_;
  std::optional<double> last_step_s_;  // the last step on the replay clock (frame or stale)
  double done_s_ = 0;                  // when the previous frame's processing ended
};

// A replay's frame period: the median gap between consecutive recorded t_left_ns (stats.h's
// median), or 1 / nominal_fps without at least two recorded frames. The default budget of
// `--replay-rate max` (a machine that just keeps up with the camera).
double replay_frame_period_s(const std::vector<std::optional<std::int64_t>>& t_left_ns,
                             double nominal_fps);

}  // namespace headloc
