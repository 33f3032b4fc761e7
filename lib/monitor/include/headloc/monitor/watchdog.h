// The run loop's watchdog (runner.h): a thread that trips when the processing thread has not
// kicked it (published a step) for limit_ms. A trip is a step of the one state machine (FAULT,
// watchdog), made on the watchdog thread at once while the processing thread may still be stuck
// inside perception, and latched so that the processing thread's next step carries it too (the
// hold time then counts from when the pipeline is back). If the step cannot be made within one
// period (the step lock is held: an output hangs), FAULT goes straight to the network outputs
// (Hooks::force) and the step is tried again every period.
//
// The thread checks every limit_ms / 4 (at least 1 ms). While the pipeline is on time it calls
// Hooks::healthy each period (systemd's WATCHDOG=1 is sent from there, so a hung pipeline stops
// feeding systemd's watchdog as well).
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include "headloc/monitor/safety_state.h"

namespace headloc {

class Watchdog {
 public:
  struct Hooks {
    // A new trip (once per silence), after it was latched and counted. Watchdog thread.
    std::function<void(const Fault&, std::uint64_t trips)> tripped;
    // Tries the trip's step within `wait`; true once it was made. Watchdog thread.
    std::function<bool(const Fault&, std::chrono::microseconds wait)> step;
    // FAULT to the outputs that need no lock (Modbus, MQTT): when the step could not be made, and
    // after an error on the watchdog thread. Must not throw.
    std::function<void()> force;
    // Every period in which the pipeline is on time. Watchdog thread.
    std::function<void()> healthy;
    // An exception of a hook: the thread ends (after force()) and hands it here.
    std::function<void(std::exception_ptr)> error;
  };

  // limit_ms: silence that trips, (0, 3.6e6]; limit_name names it in the fault's detail
  // ("watchdog_ms").
  Watchdog(double limit_ms, std::string limit_name, Hooks hooks);
  ~Watchdog();  // stop()
  Watchdog(const Watchdog&) = delete;
  Watchdog& operator=(const Watchdog&) = delete;

  void start();
  void stop();  // idempotent

  // The processing thread published a step.
  void kick();
  std::uint64_t trips() const { return trips_; }
  // A trip found elsewhere (the replay clock's watchdog): counted like the thread's.
  std::uint64_t count_trip() { return ++trips_; }
  // The trip no processing step has carried yet (and clears it).
  std::optional<Fault> take_latch();
  std::chrono::microseconds period() const { return period_; }

 private:
  void run();
  // One period's check; throws what a hook throws.
  void check(bool& tripped, bool& stepped, bool& forced, Fault& fault);

  double limit_ms_;
  std::string limit_name_;
  Hooks hooks_;
  std::chrono::microseconds period_;
  std::atomic<std::int64_t> last_kick_ns_;
  std::atomic<std::uint64_t> trips_{0};
  std::mutex latch_mutex_;
  std::optional<Fault> latch_;
  std::mutex wake_mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace headloc
