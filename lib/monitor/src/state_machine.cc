#include "headloc/monitor/state_machine.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <iomanip>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

namespace {
std::string seconds(double s) { return significant(s, 3) + " s"; }
}  // namespace

void StateMachineOptions::validate() const {
  require_option(std::isfinite(hold_time_s) && hold_time_s >= 0 && hold_time_s <= 600,
                 "hold_time_s", std::to_string(hold_time_s), "0 to 600 seconds");
}

SafetyStateMachine::SafetyStateMachine(StateMachineOptions options, SafetyState initial)
    : options_(options), state_(initial) {
  options_.validate();
}

std::optional<StateTransition> SafetyStateMachine::update(double t_in, SafetyState zone_demand,
                                                          const std::vector<Fault>& faults,
                                                          const std::string& reason) {
  // Time never runs back: a step that comes late (decided on another thread, the watchdog's, with a
  // later time) counts at the latest time seen, which only lengthens a hold.
  const double t_s = started_ ? std::max(t_in, last_t_) : t_in;
  last_t_ = t_s;
  const bool reset = reset_requested_;
  reset_requested_ = false;
  last_reset_accepted_.reset();
  last_reset_reason_.clear();
  if (!started_) {
    // The start state counts as seen at the first update: nothing has been seen before it, and a
    // start in FAULT must last the hold time of fault-free frames like any other FAULT (else the
    // first frame would leave it at once, whatever the hold time).
    started_ = true;
    for (int level = 0; level <= strictness(state_); ++level) last_seen_[level] = t_s;
  }

  const SafetyState demand = faults.empty() ? zone_demand : SafetyState::kFault;
  for (int level = 0; level <= strictness(demand); ++level) last_seen_[level] = t_s;

  const SafetyState before = state_;
  // The level the hold time allows: the strictest level still seen within hold_time_s, never
  // below the demand.
  SafetyState target = demand;
  for (int level = strictness(state_); level > strictness(demand); --level) {
    const auto& seen = last_seen_[level];
    if (seen && t_s - *seen < options_.hold_time_s) {
      target = static_cast<SafetyState>(level);
      break;
    }
  }
  const bool interlocked =
      options_.restart_interlock && commands_stop(state_) && !commands_stop(target);
  std::string why;
  if (strictness(demand) > strictness(state_)) {
    state_ = demand;
    if (!faults.empty()) {
      std::ostringstream os;
      for (std::size_t i = 0; i < faults.size(); ++i) os << (i ? "; " : "") << faults[i];
      why = os.str();
    } else {
      why = reason;
    }
  } else if (strictness(demand) < strictness(state_)) {
    if (interlocked) {
      // Leaving STOP/FAULT needs a reset; meanwhile a cleared FAULT shows as STOP.
      if (reset) {
        last_reset_accepted_ = true;
        last_reset_reason_ =
            "accepted: no stop demand and no fault for " + seconds(options_.hold_time_s);
        state_ = target;
        why = "manual reset accepted; no stop demand and no fault for " +
              seconds(options_.hold_time_s);
      } else if (state_ == SafetyState::kFault) {
        state_ = SafetyState::kStop;
        why = "faults cleared; waiting for a manual reset (restart interlock)";
      }
    } else if (target != state_) {
      state_ = target;
      why = "hold time " + seconds(options_.hold_time_s) + " elapsed; " +
            (reason.empty() ? std::string("zones clear") : reason);
    }
  }
  if (reset && !last_reset_accepted_) {
    last_reset_accepted_ = false;
    if (!options_.restart_interlock) {
      last_reset_reason_ = "refused: the restart interlock is off (nothing waits for a reset)";
    } else if (!commands_stop(before)) {
      last_reset_reason_ =
          "refused: not waiting for a reset (state " + std::string(to_string(before)) + ")";
    } else if (!faults.empty()) {
      std::ostringstream os;
      for (std::size_t i = 0; i < faults.size(); ++i) os << (i ? "; " : "") << faults[i];
      last_reset_reason_ = "refused: fault active: " + os.str();
    } else if (commands_stop(demand)) {
      last_reset_reason_ = "refused: stop demand present: " + reason;
    } else {
      const auto& seen = last_seen_[strictness(SafetyState::kStop)];
      last_reset_reason_ = "refused: a stop demand or fault " +
                           (seen ? seconds(t_s - *seen) + " ago" : std::string("recently")) +
                           ", within the hold time of " + seconds(options_.hold_time_s);
    }
  }
  // Only the reset is missing: the hold time has passed with no stop demand and no fault.
  awaiting_reset_ = options_.restart_interlock && commands_stop(state_) && !commands_stop(target);
  assert(strictness(state_) >= strictness(demand));
  if (state_ == before) return std::nullopt;
  return StateTransition{before, state_, why};
}

}  // namespace headloc
