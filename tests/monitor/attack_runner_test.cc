// Attacks on the run loop (docs/safety.md, "What the attack suite covers"): a pipeline that hangs
// past the watchdog with the restart interlock on, logs that cannot be written, and exceptions on
// the watchdog and capture threads. Each asserts the state per step (never less strict than the
// truth demands) and what the PLC reads over Modbus (a real libmodbus client on 127.0.0.1).
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "../common/command.h"
#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;
using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_sources::NoiseSource;

// Nobody in the cell; sleeps `stall` in the call after arm() (a pipeline stuck inside perception).
class HangingPerception : public PerceptionPipeline {
 public:
  explicit HangingPerception(std::chrono::milliseconds stall) : stall_(stall) {}
  void arm() { armed_ = true; }
  bool stalled() const { return stalls_ > 0; }
  int stalls() const { return stalls_; }
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override {
    if (armed_.exchange(false)) {
      stall_began_ns = steady_now_ns();
      ++stalls_;
      std::this_thread::sleep_for(stall_);
    }
    return {};
  }
  std::string describe() const override { return "hanging test perception"; }
  std::atomic<std::int64_t> stall_began_ns{0};  // steady clock when the last hang began

 private:
  std::chrono::milliseconds stall_;
  std::atomic<bool> armed_{false};
  std::atomic<int> stalls_{0};
};

std::filesystem::path temp_file(const std::string& name) {
  static const std::filesystem::path dir = test::process_temp_dir("headloc_attack_runner");
  const auto p = dir / name;
  std::filesystem::remove(p);
  return p;
}

using test::read_text;

bool has_fault(const MonitorStep& s, FaultCode code) {
  for (const Fault& f : s.faults)
    if (f.code == code) return true;
  return false;
}

// The one-zone cell with no interlock and no hold time: each step shows its own demand at once.
MonitorConfig immediate_config() {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  return c;
}

// Reads holding register `reg` of the server with a fresh libmodbus client; -1 if it failed.
int read_register(int port, int reg) {
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", port);
  if (ctx) modbus_set_slave(ctx, 1);  // only the configured unit id (1) is answered
  int value = -1;
  if (ctx && modbus_connect(ctx) == 0) {
    std::uint16_t v = 0;
    if (modbus_read_registers(ctx, reg, 1, &v) == 1) value = v;
    modbus_close(ctx);
  }
  if (ctx) modbus_free(ctx);
  return value;
}

// A PLC polling the state register every 5 ms; keeps the values it saw, repeats collapsed.
class StatePoller {
 public:
  explicit StatePoller(int port) {
    thread_ = std::thread([this, port] {
      modbus_t* ctx = modbus_new_tcp("127.0.0.1", port);
      if (ctx) modbus_set_slave(ctx, 1);  // only the configured unit id (1) is answered
      if (!ctx || modbus_connect(ctx) != 0) return;
      modbus_set_response_timeout(ctx, 2, 0);
      for (int i = 0; i < 20000 && !stop_; ++i) {  // 100 s at most
        std::uint16_t v = 0;
        if (modbus_read_registers(ctx, modbus_map::kState, 1, &v) == 1) {
          std::lock_guard<std::mutex> lock(mutex_);
          if (seen_.empty() || seen_.back() != v) seen_.push_back(v);
        }
        std::this_thread::sleep_for(5ms);
      }
      modbus_close(ctx);
      modbus_free(ctx);
    });
  }
  ~StatePoller() { stop(); }
  void stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  std::vector<int> seen() {
    std::lock_guard<std::mutex> lock(mutex_);
    return seen_;
  }
  // The value of the latest read, -1 before the first.
  int last() {
    std::lock_guard<std::mutex> lock(mutex_);
    return seen_.empty() ? -1 : seen_.back();
  }

 private:
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<int> seen_;
  std::thread thread_;
};

// The defect (issue 14, safety item 3): the watchdog wrote FAULT only to Modbus and MQTT, and the
// next step overwrote it: CLEAR -> FAULT -> CLEAR with no hold time and no reset although the
// restart interlock was on. Now a trip is a step of the state machine: FAULT at once (while the
// pipeline is still stuck), held for the hold time after the pipeline is back, then STOP until a
// reset. Two trips in one run, each needing its own reset.
TEST(AttackRunner, AWatchdogTripWithTheInterlockOnHoldsFaultThenStopUntilAReset) {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = true;
  c.state_machine.hold_time_s = 0.3;
  c.faults.frame_deadline_ms = 150;
  c.faults.watchdog_ms = 200;
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(NoiseSource::kEndless, 10ms);
  HangingPerception perception(700ms);  // far past watchdog_ms
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  StatePoller plc(modbus.port());  // the PLC reading register 0 every 5 ms
  const auto status_file = temp_file("wd_status");
  const auto events_file = temp_file("wd_events");
  JsonLinesFile status(status_file, true);
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.status_log = &status;
  out.events = &events;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;

  constexpr int kCycles = 2;
  int cycle = 0;             // trips done
  bool reset_asked = false;  // a reset was requested after this cycle's trip
  bool stop_seen = false;    // this cycle's trip has reached STOP
  int clear_frames = 0;      // CLEAR frames since the last reset
  bool after_trip = false;   // the stall of this cycle has begun
  double trip_t = -1;        // monitor time of the first watchdog step of this cycle
  int watchdog_steps = 0, frameless_watchdog_steps = 0, steps = 0, violations = 0;
  std::vector<double> stop_after_trip_s;  // per cycle: monitor time from the trip to STOP
  std::vector<double> trip_after_ms;      // per trip: the watchdog's FAULT step after the hang
  std::mutex m;                           // on_step may come from the watchdog thread
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    std::lock_guard<std::mutex> lock(m);
    if (++steps > 3000) stop = true;  // a bound, in case the state never gets there
    if (has_fault(step, FaultCode::kWatchdog)) {
      ++watchdog_steps;
      if (!frame) {
        ++frameless_watchdog_steps;
        trip_after_ms.push_back(1e-6 *
                                static_cast<double>(steady_now_ns() - perception.stall_began_ns));
      }
      if (trip_t < 0) trip_t = step.t_s;
    }
    if (after_trip) {
      // After the trip: never below STOP until a reset was requested.
      if (!reset_asked && !commands_stop(step.state)) {
        ++violations;
        ADD_FAILURE() << "cycle " << cycle << ": " << step.state << " after the watchdog trip"
                      << " without a reset (frame '" << step.frame << "')";
      }
      if (step.state == SafetyState::kStop) {
        if (!stop_seen) stop_after_trip_s.push_back(trip_t < 0 ? -1 : step.t_s - trip_t);
        stop_seen = true;
        // After the hold time the operator presses reset, once the PLC shows STOP: on a loaded
        // machine a STOP of one frame could fall between two of its reads, and the register test
        // below is about the order the PLC sees, not about the poller's luck.
        if (reset_asked || plc.last() == 3) {
          monitor.request_reset();
          reset_asked = true;
        }
      }
      if (reset_asked && step.state == SafetyState::kClear && ++clear_frames >= 5) {
        // Back in CLEAR after the reset: the next cycle.
        after_trip = false;
        if (++cycle == kCycles) stop = true;
        clear_frames = 0;
        trip_t = -1;
      }
      return;
    }
    if (step.state == SafetyState::kStop) monitor.request_reset();  // the start-up reset
    if (step.state == SafetyState::kClear && ++clear_frames >= 5) {
      perception.arm();  // the next frame hangs in the pipeline
      after_trip = true;
      reset_asked = false;
      stop_seen = false;
      clear_frames = 0;
    }
  };
  const RunSummary s = run_monitor(monitor, source, perception, out, ro);
  plc.stop();

  EXPECT_EQ(violations, 0);
  EXPECT_EQ(cycle, kCycles) << "each trip was followed by STOP and an accepted reset";
  // A trip per hang (more only if the loaded machine stalled a frame past the watchdog too).
  EXPECT_GE(s.watchdog_trips, static_cast<std::uint64_t>(kCycles));
  EXPECT_GE(frameless_watchdog_steps, kCycles)
      << "the watchdog stepped the state machine while the pipeline was still stuck";
  for (const double ms : trip_after_ms) {
    // The FAULT was out while the pipeline was still stuck (the hang lasts 700 ms).
    EXPECT_LT(ms, 700) << "the watchdog's step came only after the hang";
    std::printf("watchdog FAULT step %.0f ms after the hang began (watchdog_ms 200)\n", ms);
  }
  ASSERT_EQ(stop_after_trip_s.size(), static_cast<std::size_t>(kCycles));
  for (const double dt : stop_after_trip_s)
    EXPECT_GE(dt, c.state_machine.hold_time_s) << "STOP came before the hold time had passed";
  // What the PLC read: after every FAULT that follows a CLEAR, STOP (3) before CLEAR (0) again.
  const std::vector<int> seen = plc.seen();
  std::string text;
  for (const int v : seen) text += std::to_string(v) + " ";
  int faults_after_clear = 0;
  for (std::size_t i = 1; i < seen.size(); ++i) {
    if (seen[i] != 4 || seen[i - 1] != 0) continue;
    ++faults_after_clear;
    for (std::size_t j = i + 1; j < seen.size() && seen[j] != 3; ++j)
      EXPECT_EQ(seen[j], 4) << "register 0 left FAULT for something else than STOP: " << text;
  }
  EXPECT_GE(faults_after_clear, kCycles) << text;
  // Both logs record the watchdog step; the status log kept flowing (a line per processed frame
  // plus one per step the watchdog made; a trip that the processing thread's next step carried
  // before the watchdog got the step lock, on a loaded machine, has no line of its own).
  const std::string st = read_text(status_file);
  EXPECT_NE(st.find("\"state\": \"FAULT\", \"nearest_m\": null, \"faults\": [\"watchdog\"]"),
            std::string::npos)
      << st.substr(0, 2000);
  EXPECT_EQ(status.lines(), s.frames + static_cast<std::uint64_t>(frameless_watchdog_steps));
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"from\": \"CLEAR\", \"to\": \"FAULT\", \"reason\": \"watchdog"),
            std::string::npos)
      << ev.substr(0, 4000);
  EXPECT_NE(ev.find("\"code\": \"watchdog\""), std::string::npos);
  std::filesystem::remove(status_file);
  std::filesystem::remove(events_file);
}

// A status log that cannot be written (a full disk; /dev/full fails every flush) is a fault: the
// run publishes FAULT on Modbus, logs "fatal" in the event log, and throws OutputError naming
// the file (the program exits 3). It used to be ignored: CLEAR went on with no status log.
TEST(AttackRunner, AStatusLogThatCannotBeWrittenPublishesFaultAndThrowsOutputError) {
  MonitorConfig c = immediate_config();
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(NoiseSource::kEndless, 5ms);
  HangingPerception perception(0ms);
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  JsonLinesFile status("/dev/full", false);
  const auto events_file = temp_file("full_events");
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.status_log = &status;
  out.events = &events;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  ro.max_frames = 200;  // a bound
  std::string message;
  try {
    run_monitor(monitor, source, perception, out, ro);
    ADD_FAILURE() << "no exception: the unwritable status log was ignored";
  } catch (const OutputError& e) {
    message = e.what();
  }
  EXPECT_NE(message.find("/dev/full"), std::string::npos) << message;
  EXPECT_EQ(read_register(modbus.port(), modbus_map::kState), 4) << "FAULT for the PLC";
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"event\": \"fatal\""), std::string::npos) << ev;
  EXPECT_NE(ev.find("/dev/full"), std::string::npos) << ev;
  std::filesystem::remove(events_file);
}

// An event log that cannot be written fails at its first line (the start event) with OutputError
// naming it; FAULT stands on Modbus. It used to run to the end and exit 0.
TEST(AttackRunner, AnEventLogThatCannotBeWrittenThrowsOutputError) {
  MonitorConfig c = immediate_config();
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(30, 5ms);
  HangingPerception perception(0ms);
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  EventLog events("/dev/full");
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  std::string message;
  try {
    run_monitor(monitor, source, perception, out, RunOptions{});
    ADD_FAILURE() << "no exception: the unwritable event log was ignored";
  } catch (const OutputError& e) {
    message = e.what();
  }
  EXPECT_NE(message.find("/dev/full"), std::string::npos) << message;
  EXPECT_EQ(read_register(modbus.port(), modbus_map::kState), 4);
}

// An exception on the watchdog thread (here from the step hook, which the watchdog's step calls
// like any other) reaches the run loop's handler: FAULT published, "fatal" logged, the exception
// rethrown by run_monitor; never std::terminate.
TEST(AttackRunner, AnExceptionOnTheWatchdogThreadReachesTheHandler) {
  MonitorConfig c = immediate_config();
  c.faults.frame_deadline_ms = 100;  // the watchdog may not be shorter than the frame deadline
  c.faults.watchdog_ms = 100;
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(NoiseSource::kEndless, 5ms);
  HangingPerception perception(600ms);
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const auto events_file = temp_file("wd_throw_events");
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  ro.max_frames = 400;  // a bound
  std::atomic<int> frames{0};
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (frame && ++frames == 5) perception.arm();
    if (!frame && has_fault(step, FaultCode::kWatchdog))
      throw std::runtime_error("test hook failed on the watchdog step");
  };
  std::string message;
  try {
    run_monitor(monitor, source, perception, out, ro);
    ADD_FAILURE() << "no exception from the watchdog step";
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  EXPECT_EQ(message, "test hook failed on the watchdog step");
  EXPECT_EQ(read_register(modbus.port(), modbus_map::kState), 4);
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"event\": \"fatal\", \"error\": \"test hook failed on the watchdog step\""),
            std::string::npos)
      << ev;
  std::filesystem::remove(events_file);
}

// A source that throws where no exception was expected (its statistics, on the capture thread)
// used to call std::terminate (the process aborted with 134). Now it reaches the handler: FAULT,
// "fatal" logged, the exception rethrown by run_monitor.
class ThrowingStatsSource : public NoiseSource {
 public:
  ThrowingStatsSource() : NoiseSource(kEndless, 5ms) {}
  SourceStats stats() const override {
    if (++calls_ > 20) throw Error("test source: statistics unavailable");
    return NoiseSource::stats();
  }

 private:
  mutable std::atomic<int> calls_{0};
};

TEST(AttackRunner, AnExceptionOnTheCaptureThreadReachesTheHandler) {
  MonitorConfig c = immediate_config();
  Monitor monitor(c, test_rig(), std::nullopt);
  ThrowingStatsSource source;
  HangingPerception perception(0ms);
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const auto events_file = temp_file("capture_throw_events");
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  RunOptions ro;
  ro.max_frames = 400;  // a bound
  std::string message;
  try {
    run_monitor(monitor, source, perception, out, ro);
    ADD_FAILURE() << "no exception from the capture thread";
  } catch (const Error& e) {
    message = e.what();
  }
  EXPECT_EQ(message, "test source: statistics unavailable");
  EXPECT_EQ(read_register(modbus.port(), modbus_map::kState), 4);
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"event\": \"fatal\""), std::string::npos) << ev;
  std::filesystem::remove(events_file);
}

}  // namespace
}  // namespace headloc
