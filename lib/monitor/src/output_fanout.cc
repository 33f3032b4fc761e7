#include "headloc/monitor/output_fanout.h"

#include <utility>

#include "headloc/core/format.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/live_view.h"

namespace headloc {

namespace {

using Json = nlohmann::ordered_json;

std::string state_text(SafetyState s) { return std::string(to_string(s)); }

}  // namespace

std::string mqtt_state_json(const MonitorStep& step) {
  Json j{{"state", state_text(step.state)},
         {"nearest_m", json_of(step.nearest_m)},
         {"faults", json_of(step.faults)},
         {"frame", step.frame},
         {"t", round_to(step.t_s, 3)}};
  if (step.separation) j["separation"] = json_of(*step.separation);
  if (step.attention) j["attention"] = json_of(*step.attention, step.people);
  return json_text(j);
}

std::string mqtt_fault_json(FaultCode code) {
  return json_text(Json{{"state", "FAULT"},
                        {"nearest_m", nullptr},
                        {"faults", Json::array({std::string(to_string(code))})},
                        {"frame", ""},
                        {"t", nullptr}});
}

OutputFanout::OutputFanout(const MonitorOutputs& outputs, StepHook on_step)
    : out_(outputs), on_step_(std::move(on_step)) {}

void OutputFanout::log_event(double t_s, const std::string& event, const Json& fields) {
  std::lock_guard<std::mutex> lock(log_mutex_);
  if (out_.events) out_.events->log(t_s, event, fields);
  if (out_.mqtt) out_.mqtt->publish_event(json_text(event_json(t_s, event, fields, false)));
}

void OutputFanout::publish(const MonitorStep& step, const StereoFrame* frame, bool from_watchdog,
                           const std::function<bool()>& superseded,
                           const std::function<void()>& published) {
  if (out_.modbus && !superseded()) {
    if (from_watchdog) {
      out_.modbus->force_fault(fault_bits(step.faults));
    } else {
      ModbusSnapshot snap;
      snap.state = step.state;
      snap.nearest_m = step.nearest_m;
      snap.faults = fault_bits(step.faults);
      snap.awaiting_reset = step.awaiting_reset;
      snap.people = static_cast<int>(step.people.size());
      if (step.attention) snap.not_facing_in_slow_stop = step.attention->not_facing_in_slow_stop;
      out_.modbus->update(snap);
    }
  }
  const bool attention_changed = step.attention && !step.attention->changes.empty();
  if (out_.mqtt && (step.transition || step.index == 0 || attention_changed) && !superseded())
    out_.mqtt->publish_state(mqtt_state_json(step));
  if ((frame || from_watchdog) && out_.status_log) out_.status_log->write(status_line(step));
  {
    std::lock_guard<std::mutex> lock(log_mutex_);
    if (out_.events) out_.events->log_step(step);
  }
  if (out_.mqtt && step.transition)
    out_.mqtt->publish_event(json_text(event_json(step.t_s, "state",
                                                  Json{{"frame", step.frame},
                                                       {"from", state_text(step.transition->from)},
                                                       {"to", state_text(step.transition->to)},
                                                       {"reason", step.transition->reason}},
                                                  false)));
  if (out_.mqtt && attention_changed)
    for (const AttentionStatus::Change& c : step.attention->changes) {
      Json j{{"frame", step.frame}};
      j.update(json_of(c));
      out_.mqtt->publish_event(json_text(event_json(step.t_s, "attention", j, false)));
    }
  if (step.transition) ++state_changes_;
  if (published) published();
  if (on_step_) on_step_(step, frame);
}

void OutputFanout::force_fault(FaultCode code, const MonitorStep* step) noexcept {
  try {
    if (out_.modbus)
      out_.modbus->force_fault(step ? fault_bits(step->faults) : static_cast<std::uint32_t>(code));
  } catch (...) {
  }
  try {
    if (out_.mqtt) out_.mqtt->publish_state(step ? mqtt_state_json(*step) : mqtt_fault_json(code));
  } catch (...) {
  }
}

void OutputFanout::publish_fatal(const std::optional<MonitorStep>& step, const std::string& what,
                                 double t_s, bool locked) noexcept {
  force_fault(FaultCode::kRunError, step ? &*step : nullptr);
  // FAULT is out above; what follows tells why, each output on its own so that one that throws
  // does not silence the others. The outer try: building the message or taking the log lock can
  // throw too (memory, a broken mutex), and nothing may leave this function.
  try {
    const Json fatal{{"error", what}};
    try {
      if (out_.mqtt) out_.mqtt->publish_event(json_text(event_json(t_s, "fatal", fatal, false)));
    } catch (...) {
    }
    if (!locked) return;
    try {
      if (out_.status_log && step) out_.status_log->write(status_line(*step));
    } catch (...) {
    }
    const std::lock_guard<std::mutex> log_lock(log_mutex_);
    try {
      if (out_.events && step) out_.events->log_step(*step);
    } catch (...) {
    }
    try {
      if (out_.events) out_.events->log(t_s, "fatal", fatal);
    } catch (...) {
    }
  } catch (...) {
  }
}

void OutputFanout::show(const MonitorStep& step, const cv::Mat& image, bool rectified,
                        double response_ms) {
  if (out_.view && out_.view->wants_frames())
    out_.view->submit(step, image, rectified, response_ms);
}

void OutputFanout::publish_metrics(const MetricsSnapshot& m) {
  if (out_.mqtt) out_.mqtt->publish_metrics(metrics_json(m));
}

}  // namespace headloc
