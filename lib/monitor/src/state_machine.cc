#include "headloc/monitor/state_machine.h"

#include <cassert>
#include <cmath>
#include <iomanip>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

namespace {
std::string seconds(double s) {
  std::ostringstream os;
  os << std::setprecision(3) << s << " s";
  return os.str();
}
}  // namespace

void StateMachineOptions::validate() const {
  require_option(std::isfinite(hold_time_s) && hold_time_s >= 0 && hold_time_s <= 600,
                 "hold_time_s", std::to_string(hold_time_s), "0 to 600 seconds");
}

SafetyStateMachine::SafetyStateMachine(StateMachineOptions options, SafetyState initial)
    : options_(options), state_(initial) {
  options_.validate();
}

std::optional<StateTransition> SafetyStateMachine::update(double t_s, SafetyState zone_demand,
                                                          const std::vector<Fault>& faults,
                                                          const std::string& reason) {
  const bool reset = reset_requested_;
  reset_requested_ = false;
  last_reset_accepted_.reset();

  const SafetyState demand = faults.empty() ? zone_demand : SafetyState::kFault;
  for (int level = 0; level <= strictness(demand); ++level) last_seen_[level] = t_s;

  const SafetyState before = state_;
  std::string why;
  if (strictness(demand) > strictness(state_)) {
    state_ = demand;
    awaiting_reset_ = false;
    if (!faults.empty()) {
      std::ostringstream os;
      for (std::size_t i = 0; i < faults.size(); ++i) os << (i ? "; " : "") << faults[i];
      why = os.str();
    } else {
      why = reason;
    }
  } else if (strictness(demand) < strictness(state_)) {
    // Step down to the strictest level still seen within the hold time (never below demand).
    SafetyState target = demand;
    for (int level = strictness(state_); level > strictness(demand); --level) {
      const auto& seen = last_seen_[level];
      if (seen && t_s - *seen < options_.hold_time_s) {
        target = static_cast<SafetyState>(level);
        break;
      }
    }
    if (options_.restart_interlock && commands_stop(state_) && !commands_stop(target)) {
      // Leaving STOP/FAULT needs a reset; meanwhile a cleared FAULT shows as STOP.
      if (reset) {
        last_reset_accepted_ = true;
        awaiting_reset_ = false;
        state_ = target;
        why = "manual reset accepted; no stop demand and no fault for " +
              seconds(options_.hold_time_s);
      } else {
        awaiting_reset_ = true;
        if (state_ == SafetyState::kFault) {
          state_ = SafetyState::kStop;
          why = "faults cleared; waiting for a manual reset (restart interlock)";
        }
      }
    } else if (target != state_) {
      state_ = target;
      why = "hold time " + seconds(options_.hold_time_s) + " elapsed; " +
            (reason.empty() ? std::string("zones clear") : reason);
    }
  }
  if (reset && !last_reset_accepted_) last_reset_accepted_ = false;
  assert(strictness(state_) >= strictness(demand));
  if (state_ == before) return std::nullopt;
  return StateTransition{before, state_, why};
}

}  // namespace headloc
