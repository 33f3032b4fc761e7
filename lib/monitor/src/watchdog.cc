#include "headloc/monitor/watchdog.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/io/frame_source.h"  // steady_now_ns

namespace headloc {

Watchdog::Watchdog(double limit_ms, std::string limit_name, Hooks hooks)
    : limit_ms_(limit_ms),
      limit_name_(std::move(limit_name)),
      hooks_(std::move(hooks)),
      period_(std::max<long>(1000, static_cast<long>(limit_ms * 250))),
      last_kick_ns_(steady_now_ns()) {
  require_option(std::isfinite(limit_ms) && limit_ms > 0 && limit_ms <= 3.6e6, limit_name_,
                 fixed(limit_ms, 1), "a positive number of ms");
}

Watchdog::~Watchdog() { stop(); }

void Watchdog::start() {
  last_kick_ns_ = steady_now_ns();
  thread_ = std::thread([this] { run(); });
}

void Watchdog::stop() {
  {
    std::lock_guard<std::mutex> lock(wake_mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void Watchdog::kick() { last_kick_ns_ = steady_now_ns(); }

std::optional<Fault> Watchdog::take_latch() {
  std::lock_guard<std::mutex> lock(latch_mutex_);
  return std::exchange(latch_, std::nullopt);
}

void Watchdog::check(bool& tripped, bool& stepped, bool& forced, Fault& fault) {
  const std::int64_t silent = steady_now_ns() - last_kick_ns_.load();
  if (silent <= static_cast<std::int64_t>(limit_ms_ * 1e6)) {
    tripped = false;
    if (hooks_.healthy) hooks_.healthy();
    return;
  }
  if (!tripped) {
    tripped = true;
    stepped = forced = false;
    fault = {FaultCode::kWatchdog, "pipeline silent for " + std::to_string(silent / 1000000) +
                                       " ms (" + limit_name_ + " " + fixed(limit_ms_, 0) + ")"};
    {
      std::lock_guard<std::mutex> latch(latch_mutex_);
      latch_ = fault;
    }
    const std::uint64_t trips = ++trips_;  // after the latch (a step reads them the other way)
    if (hooks_.tripped) hooks_.tripped(fault, trips);
  }
  if (stepped) return;
  if (hooks_.step && hooks_.step(fault, period_)) {
    stepped = true;
  } else if (!forced) {
    forced = true;
    if (hooks_.force) hooks_.force();
  }
}

void Watchdog::run() {
  try {
    bool tripped = false, stepped = false, forced = false;
    Fault fault{FaultCode::kWatchdog, ""};
    while (true) {
      {
        std::unique_lock<std::mutex> lock(wake_mutex_);
        if (wake_.wait_for(lock, period_, [&] { return stop_; })) break;
      }
      check(tripped, stepped, forced, fault);
    }
  } catch (...) {
    if (hooks_.error) hooks_.error(std::current_exception());
    // FAULT at once: the processing thread, which rethrows this, may still be stuck.
    if (hooks_.force) hooks_.force();
  }
}

}  // namespace headloc
