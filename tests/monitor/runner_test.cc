// The run loop's threads: newest pair wins when processing is late, stale and lost sources give
// FAULT, the watchdog sets FAULT in the Modbus registers while the pipeline is stuck.
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "../common/temp_dir.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"

namespace headloc {
namespace {

using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_sources::NoiseSource;

using namespace std::chrono_literals;

class SlowPerception : public PerceptionPipeline {
 public:
  std::chrono::milliseconds delay{0};
  std::uint64_t stall_on = ~0ull;  // this frame sleeps stall
  std::chrono::milliseconds stall{0};
  std::vector<std::uint64_t> seen;
  std::atomic<std::size_t> calls{0};  // read by other threads
  std::atomic<bool> stalling{false};  // inside the stall (read by other threads)
  PerceptionResult process(const StereoFrame& f, const SearchPlan&) override {
    seen.push_back(f.sequence);
    ++calls;
    if (f.sequence == stall_on) {
      stalling = true;
      std::this_thread::sleep_for(stall);
      stalling = false;
    } else {
      std::this_thread::sleep_for(delay);
    }
    return {};
  }
  std::string describe() const override { return "slow test perception"; }
};

MonitorConfig test_config() {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  c.faults.frame_deadline_ms = 150;
  c.faults.watchdog_ms = 150;  // not shorter than the frame deadline
  return c;
}

TEST(RunMonitor, TheNewestPairWinsWhenProcessingIsLate) {
  Monitor monitor(test_config(), test_rig(), std::nullopt);
  NoiseSource source(30, 5ms, ReadStatus::kEnd);
  SlowPerception perception;
  perception.delay = 25ms;  // 5x slower than the camera
  const RunSummary s = run_monitor(monitor, source, perception, {}, RunOptions{});
  EXPECT_EQ(s.end_reason, "end of replay");
  EXPECT_GT(s.mailbox_dropped, 10u);
  EXPECT_EQ(s.frames + s.mailbox_dropped, 30u) << "every pair processed or counted";
  for (std::size_t i = 1; i < perception.seen.size(); ++i)
    EXPECT_GT(perception.seen[i], perception.seen[i - 1]);  // never an old pair after a newer one
}

// The end of a fixed-rate replay never replaces the last, untaken pair: the newest pair wins only
// over older pairs.
TEST(RunMonitor, TheLastPairIsProcessedWhenTheReplayEndsWhileProcessingIsBusy) {
  Monitor monitor(test_config(), test_rig(), std::nullopt);
  NoiseSource source(6, 5ms, ReadStatus::kEnd);
  SlowPerception perception;
  perception.delay = 30ms;  // the last pair arrives while the one before is still processed
  const RunSummary s = run_monitor(monitor, source, perception, {}, RunOptions{});
  EXPECT_EQ(s.end_reason, "end of replay");
  ASSERT_FALSE(perception.seen.empty());
  EXPECT_EQ(perception.seen.back(), 5u);
  EXPECT_EQ(s.frames + s.mailbox_dropped, 6u);
}

TEST(RunMonitor, ALostCameraEndsInFault) {
  Monitor monitor(test_config(), test_rig(), std::nullopt);
  NoiseSource source(3, 1ms, ReadStatus::kLost);
  SlowPerception perception;
  RunOptions ro;
  ro.lossless = true;
  const RunSummary s = run_monitor(monitor, source, perception, {}, ro);
  EXPECT_TRUE(s.camera_lost);
  EXPECT_NE(s.end_reason.find("No such device"), std::string::npos) << s.end_reason;
  EXPECT_EQ(s.final_state, SafetyState::kFault);
}

TEST(RunMonitor, NoFrameWithinTheDeadlineIsAStaleFault) {
  Monitor monitor(test_config(), test_rig(), std::nullopt);
  NoiseSource source(3, 1ms, ReadStatus::kTimeout);  // then silence
  SlowPerception perception;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  bool stale = false;
  int frameless = 0;
  // A frameless step with frame_stale (FAULT). On a slow machine (ThreadSanitizer) the watchdog's
  // own frameless step may come first: keep waiting for the stale one, at most 50 steps.
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (frame) return;
    ++frameless;
    const bool has_stale = std::any_of(step.faults.begin(), step.faults.end(), [](const Fault& f) {
      return f.code == FaultCode::kFrameStale;
    });
    if (has_stale && step.state == SafetyState::kFault) stale = true;
    if (stale || frameless >= 50) stop = true;
  };
  const RunSummary s = run_monitor(monitor, source, perception, {}, ro);
  EXPECT_TRUE(stale);
  EXPECT_GE(s.timeouts, 1u);
  EXPECT_EQ(s.end_reason, "stopped");
}

TEST(RunMonitor, TheWatchdogSetsFaultWhileThePipelineIsStuck) {
  Monitor monitor(test_config(), test_rig(), std::nullopt);
  NoiseSource source(6, 5ms, ReadStatus::kEnd);
  SlowPerception perception;
  perception.stall_on = 3;
  perception.stall = 600ms;  // far past watchdog_ms = 150
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const std::filesystem::path events_file = test::process_temp_dir("headloc_wd") / "events";
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  RunOptions ro;
  ro.lossless = true;
  // A PLC polling the state register while the pipeline is stuck: FAULT must show before the
  // stall ends (followed as an event, bounded: 2000 polls of 5 ms at most).
  std::atomic<bool> fault_during_stall{false};
  std::atomic<bool> run_over{false};
  std::thread reader([&] {
    modbus_t* ctx = modbus_new_tcp("127.0.0.1", modbus.port());
    if (!ctx) return;
    modbus_set_slave(ctx, mo.unit_id);  // only the configured unit id is answered
    if (modbus_connect(ctx) == 0)
      for (int i = 0; i < 2000 && !run_over && !fault_during_stall; ++i) {
        std::uint16_t reg = 0;
        const bool in_stall = perception.stalling;
        if (in_stall && modbus_read_registers(ctx, modbus_map::kState, 1, &reg) == 1 &&
            reg == static_cast<int>(SafetyState::kFault) && perception.stalling)
          fault_during_stall = true;
        std::this_thread::sleep_for(5ms);
      }
    modbus_close(ctx);
    modbus_free(ctx);
  });
  const RunSummary s = run_monitor(monitor, source, perception, out, ro);
  run_over = true;
  reader.join();
  // At least one trip: on a loaded machine (sanitizers, both cores busy) an ordinary step may
  // also take longer than watchdog_ms, and that trip is right too.
  EXPECT_GE(s.watchdog_trips, 1u);
  EXPECT_TRUE(fault_during_stall) << "FAULT in the register while the pipeline was stuck";
  std::ifstream in(events_file);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(all.find("\"code\": \"watchdog\""), std::string::npos) << all;
  std::filesystem::remove(events_file);
}

std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

bool has_fault(const MonitorStep& s, FaultCode code) {
  for (const Fault& f : s.faults)
    if (f.code == code) return true;
  return false;
}

// processing_overrun covers the whole step, not only the time the pipeline reports: a pipeline
// that reports 0 ms but takes 80 ms overruns that frame; outputs (here the step hook) that take
// 80 ms make the next step carry the overrun.
TEST(RunMonitor, ProcessingOverrunCoversPerceptionTheStepAndTheOutputs) {
  MonitorConfig c = test_config();
  c.faults.max_processing_ms = 50;
  c.faults.watchdog_ms = 1000;
  c.faults.frame_deadline_ms = 1000;
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(20, 2ms, ReadStatus::kEnd);
  SlowPerception perception;
  perception.stall_on = 5;  // reports time_ms 0 (a default result)
  perception.stall = 80ms;
  RunOptions ro;
  ro.lossless = true;
  std::vector<std::pair<std::string, bool>> overrun;  // frame, processing_overrun
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (!frame) return;
    overrun.emplace_back(step.frame, has_fault(step, FaultCode::kProcessingOverrun));
    if (step.frame == "10") std::this_thread::sleep_for(80ms);  // slow outputs
  };
  run_monitor(monitor, source, perception, {}, ro);
  ASSERT_EQ(overrun.size(), 20u);
  for (const auto& [name, fault] : overrun) {
    const bool expected = name == "5" || name == "11";
    EXPECT_EQ(fault, expected) << "frame " << name;
  }
}

// Register 5 shows the real "waiting for reset"; the start-up FAULT lasts the hold time; every
// reset request is in the event log, refused or accepted, with the reason.
TEST(RunMonitor, ModbusShowsWaitingForResetAndEveryResetIsLoggedWithItsReason) {
  MonitorConfig c = test_config();
  c.state_machine.restart_interlock = true;
  c.state_machine.hold_time_s = 0.2;
  c.faults.watchdog_ms = 1000;  // the Modbus reads in the hook must not trip it on a loaded machine
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(NoiseSource::kEndless, 5ms);
  SlowPerception perception;
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const std::filesystem::path events_file = test::process_temp_dir("headloc_reset") / "events";
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", modbus.port());
  modbus_set_slave(ctx, 1);  // only the configured unit id (1) is answered
  ASSERT_EQ(modbus_connect(ctx), 0);
  struct Seen {
    SafetyState state;
    double t;
    int reg_state, reg_waiting;
  };
  std::vector<Seen> seen;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame*) {
    std::uint16_t regs[6] = {};
    const bool ok = modbus_read_registers(ctx, 0, 6, regs) == 6;
    seen.push_back({step.state, step.t_s, ok ? regs[modbus_map::kState] : -1,
                    ok ? regs[modbus_map::kAwaitingReset] : -1});
    if (seen.size() == 2) monitor.request_reset();  // during the start-up FAULT: refused
    if (step.state == SafetyState::kStop && seen.size() > 2 &&
        seen[seen.size() - 2].state == SafetyState::kStop)
      monitor.request_reset();  // waiting for it: accepted
    if (step.state == SafetyState::kClear || seen.size() > 2000) stop = true;
  };
  run_monitor(monitor, source, perception, out, ro);
  modbus_close(ctx);
  modbus_free(ctx);
  ASSERT_GE(seen.size(), 3u);
  EXPECT_EQ(seen.back().state, SafetyState::kClear);
  bool waiting_shown = false;
  for (const Seen& s : seen) {
    EXPECT_EQ(s.reg_state, static_cast<int>(s.state));
    // The start-up FAULT is held for the hold time (it used to be left at the first frame).
    if (s.t - seen.front().t < c.state_machine.hold_time_s - 1e-9) {
      EXPECT_EQ(s.state, SafetyState::kFault) << "at " << s.t - seen.front().t << " s";
    }
    EXPECT_EQ(s.reg_waiting, s.state == SafetyState::kStop ? 1 : 0) << s.state;
    waiting_shown = waiting_shown || s.reg_waiting == 1;
  }
  EXPECT_TRUE(waiting_shown) << "register 5 showed the wait for the reset";
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"accepted\": false, \"reason\": \"refused: "), std::string::npos) << ev;
  EXPECT_NE(ev.find("\"accepted\": true, \"reason\": \"accepted: "), std::string::npos) << ev;
  std::filesystem::remove(events_file);
}

// An exception from an output (here the step hook) reaches the one handler: FAULT on Modbus, the
// event "fatal" with the message, and the exception rethrown for the program's exit code.
TEST(RunMonitor, AnExceptionFromAnOutputPublishesFaultLogsItAndIsRethrown) {
  MonitorConfig c = test_config();
  c.faults.watchdog_ms = 1000;
  Monitor monitor(c, test_rig(), std::nullopt);
  NoiseSource source(NoiseSource::kEndless, 5ms);
  SlowPerception perception;
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const std::filesystem::path events_file = test::process_temp_dir("headloc_fatal") / "events";
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  RunOptions ro;
  ro.max_frames = 100;  // a bound
  SafetyState before = SafetyState::kFault;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame*) {
    before = step.state;
    if (step.index == 5) throw std::runtime_error("output hook failed");
  };
  EXPECT_THROW(
      {
        try {
          run_monitor(monitor, source, perception, out, ro);
        } catch (const std::runtime_error& e) {
          EXPECT_STREQ(e.what(), "output hook failed");
          throw;
        }
      },
      std::runtime_error);
  EXPECT_EQ(before, SafetyState::kClear);
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", modbus.port());
  modbus_set_slave(ctx, 1);  // only the configured unit id (1) is answered
  ASSERT_EQ(modbus_connect(ctx), 0);
  std::uint16_t reg = 0;
  EXPECT_EQ(modbus_read_registers(ctx, modbus_map::kState, 1, &reg), 1);
  EXPECT_EQ(reg, 4) << "FAULT for the PLC";
  modbus_close(ctx);
  modbus_free(ctx);
  const std::string ev = read_text(events_file);
  EXPECT_NE(ev.find("\"event\": \"fatal\", \"error\": \"output hook failed\""), std::string::npos)
      << ev;
  std::filesystem::remove(events_file);
}

}  // namespace
}  // namespace headloc
