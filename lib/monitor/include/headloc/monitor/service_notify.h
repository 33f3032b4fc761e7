// systemd's service notifications (sd_notify(3), libsystemd): READY=1 once the monitor has started
// (the unit is Type=notify), WATCHDOG=1 from the run loop's own watchdog while the state machine's
// steps are on time (WatchdogSec= in the unit: a hung pipeline stops feeding it, and systemd
// restarts the service), STOPPING=1 at the end. Without NOTIFY_SOCKET (not started by systemd)
// every call does nothing.
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace headloc {

class ServiceNotifier {
 public:
  // Reads NOTIFY_SOCKET and WATCHDOG_USEC (sd_watchdog_enabled) from the environment.
  ServiceNotifier();

  bool enabled() const { return enabled_; }
  // systemd's watchdog interval (WatchdogSec=), 0 when off.
  std::chrono::microseconds watchdog_interval() const { return watchdog_; }

  // READY=1 with a STATUS= line.
  void ready(const std::string& status);
  // WATCHDOG=1, at most every min_period() (the run loop's watchdog calls it every period in which
  // the pipeline is on time). Thread-safe.
  void watchdog();
  void stopping();
  // A third of systemd's watchdog interval, at most 1 s (systemd advises well under the interval).
  std::chrono::microseconds min_period() const;

 private:
  void send(const std::string& message);
  bool enabled_ = false;
  std::chrono::microseconds watchdog_{0};
  std::mutex mutex_;
  std::int64_t last_watchdog_ns_ = 0;
  bool sent_watchdog_ = false;
};

}  // namespace headloc
