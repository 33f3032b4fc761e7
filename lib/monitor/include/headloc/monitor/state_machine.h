// The safety state machine: CLEAR < WARNING < SLOW < STOP, and FAULT (commands as STOP).
//
// Rules (docs/safety.md):
//  - The demand of a frame is FAULT if any fault is active, else the state the zones demand.
//  - A stricter demand is entered at once (the same update).
//  - A less strict state is entered only after no demand at or above the current level has been
//    seen for hold_time_s; it steps down to the strictest level still seen within the hold time.
//  - With restart_interlock, leaving STOP or FAULT for a state below STOP also needs a manual
//    reset; the reset is accepted only when the hold time has passed with no stop demand and no
//    fault. A FAULT whose faults have cleared becomes STOP while it waits for the reset.
//  - The state is never less strict than the current demand.
//  - The start state (FAULT) counts as seen at the first update: it is left only after hold_time_s
//    of fault-free frames, and with the restart interlock only through STOP and a reset (start-up
//    needs a reset, as after any other stop).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "headloc/monitor/safety_state.h"

namespace headloc {

struct StateMachineOptions {
  double hold_time_s = 1.0;       // seconds a level must stay clear before stepping down, [0, 600]
  bool restart_interlock = true;  // leaving STOP/FAULT needs request_reset()
  void validate() const;
};

struct StateTransition {
  SafetyState from = SafetyState::kClear;
  SafetyState to = SafetyState::kClear;
  std::string reason;  // why: the zone and person, the faults, "hold time elapsed", "reset"
};

class SafetyStateMachine {
 public:
  // Starts in initial (FAULT by default: nothing has been seen yet, so nothing is known safe).
  explicit SafetyStateMachine(StateMachineOptions options = {},
                              SafetyState initial = SafetyState::kFault);

  // One frame at time t_s (seconds; a time before the previous update's counts as that one).
  // zone_demand is what the zones demand; faults are the active faults; reason describes
  // zone_demand (e.g. "track 3 at 0.84 m in 'danger'"). Returns the transition if the state
  // changed.
  std::optional<StateTransition> update(double t_s, SafetyState zone_demand,
                                        const std::vector<Fault>& faults,
                                        const std::string& reason);

  // Asks for a manual reset (operator button, PLC coil). Consumed by the next update: accepted only
  // if leaving STOP is allowed then, otherwise ignored (a reset is never remembered for later).
  void request_reset() { reset_requested_ = true; }

  SafetyState state() const { return state_; }
  // True while the state is STOP only because the interlock waits for a reset: the hold time has
  // passed with no stop demand and no fault (Modbus register 5). False during the hold time and
  // while a stop demand or a fault is present.
  bool awaiting_reset() const { return awaiting_reset_; }
  // What the last update did with a reset request: nullopt if none was pending.
  std::optional<bool> last_reset_accepted() const { return last_reset_accepted_; }
  // Why: "accepted: ..." or "refused: ..." (a fault, a stop demand, the hold time, nothing to
  // reset); empty if no reset was pending.
  const std::string& last_reset_reason() const { return last_reset_reason_; }
  const StateMachineOptions& options() const { return options_; }

 private:
  StateMachineOptions options_;
  SafetyState state_;
  // Last time a demand at or above each level was seen (index = strictness).
  std::array<std::optional<double>, 5> last_seen_{};
  bool started_ = false;  // an update has been made (the start state's time is set)
  double last_t_ = 0;     // the latest update's time
  bool reset_requested_ = false;
  bool awaiting_reset_ = false;
  std::optional<bool> last_reset_accepted_;
  std::string last_reset_reason_;
};

}  // namespace headloc
