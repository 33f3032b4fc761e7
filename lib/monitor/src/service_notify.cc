#include "headloc/monitor/service_notify.h"

#include <systemd/sd-daemon.h>

#include <algorithm>
#include <cstdlib>

#include "headloc/io/frame_source.h"  // steady_now_ns

namespace headloc {

ServiceNotifier::ServiceNotifier() {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  enabled_ = socket && *socket;
  std::uint64_t usec = 0;
  if (enabled_ && sd_watchdog_enabled(0, &usec) > 0) watchdog_ = std::chrono::microseconds(usec);
}

std::chrono::microseconds ServiceNotifier::min_period() const {
  const std::chrono::microseconds second(1000000);
  return watchdog_.count() > 0 ? std::min(second, watchdog_ / 3) : second;
}

void ServiceNotifier::send(const std::string& message) {
  // A failed notification is not a fault of the monitor: systemd's own watchdog then acts.
  if (enabled_) sd_notify(0, message.c_str());
}

void ServiceNotifier::ready(const std::string& status) { send("READY=1\nSTATUS=" + status); }

void ServiceNotifier::watchdog() {
  if (!enabled_) return;
  const std::int64_t now = steady_now_ns();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto since = std::chrono::nanoseconds(now - last_watchdog_ns_);
    if (sent_watchdog_ && since < min_period()) return;
    sent_watchdog_ = true;
    last_watchdog_ns_ = now;
  }
  send("WATCHDOG=1");
}

void ServiceNotifier::stopping() { send("STOPPING=1"); }

}  // namespace headloc
