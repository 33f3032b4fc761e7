// The run loop's outputs (runner.h): every step goes to Modbus, MQTT, the status log and the
// event log here, and so do the run's events, the fatal error's FAULT and the live view's frames.
//
// Failures, as the run loop needs them: a log that cannot be written throws OutputError out of
// publish()/log_event() (the run loop's one handler then publishes FAULT and ends the run, exit
// 3); MQTT and Modbus never throw here (they queue or keep serving, and report themselves);
// force_fault() and publish_fatal() throw nothing at all, so that the watchdog and the handler
// always reach every output that still works.
//
// Threads: publish() is called with the run loop's step lock held (one step at a time); the event
// log is shared by the steps and the other events under the fan-out's own log lock (lock order:
// step lock, then log lock).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <mutex>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "headloc/monitor/metrics.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/runner.h"

namespace headloc {

class OutputFanout {
 public:
  using StepHook = std::function<void(const MonitorStep&, const StereoFrame*)>;
  OutputFanout(const MonitorOutputs& outputs, StepHook on_step);

  // An event to the event log and MQTT <prefix>/event; fields an object (or null).
  void log_event(double t_s, const std::string& event,
                 const nlohmann::ordered_json& fields = nullptr);

  // One step's outputs. superseded() true: a watchdog FAULT came after this step was decided, so
  // the network outputs keep the FAULT (the next step carries the trip). A watchdog step forces
  // FAULT into the Modbus registers (it leaves the heartbeat, which counts processed frames) and
  // writes a status line although it has no frame. Then published() (the run loop kicks its
  // watchdog there: a slow step hook counts towards the next step) and the step hook.
  void publish(const MonitorStep& step, const StereoFrame* frame, bool from_watchdog,
               const std::function<bool()>& superseded,
               const std::function<void()>& published = {});

  // FAULT (code, or step's faults when given) to Modbus and MQTT only, without the step lock.
  void force_fault(FaultCode code, const MonitorStep* step = nullptr) noexcept;

  // The error that ends the run: FAULT (step, when the state machine could still make it) to every
  // output that works and the event "fatal"; the logs only when the step lock is held (locked).
  void publish_fatal(const std::optional<MonitorStep>& step, const std::string& what, double t_s,
                     bool locked) noexcept;

  // The live view, while it has a viewer: the step on its image (empty: the last image).
  void show(const MonitorStep& step, const cv::Mat& image, bool rectified, double response_ms);
  void publish_metrics(const MetricsSnapshot& m);

  std::uint64_t state_changes() const { return state_changes_; }

 private:
  MonitorOutputs out_;
  StepHook on_step_;
  std::mutex log_mutex_;  // the event log
  std::atomic<std::uint64_t> state_changes_{0};
};

// The MQTT state message of FAULT for code when no step can be made (watchdog, fatal).
std::string mqtt_fault_json(FaultCode code);

}  // namespace headloc
