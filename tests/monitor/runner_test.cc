// The run loop's threads: newest pair wins when processing is late, stale and lost sources give
// FAULT, the watchdog sets FAULT in the Modbus registers while the pipeline is stuck.
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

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
  PerceptionResult process(const StereoFrame& f, const SearchPlan&) override {
    seen.push_back(f.sequence);
    ++calls;
    std::this_thread::sleep_for(f.sequence == stall_on ? stall : delay);
    return {};
  }
  std::string describe() const override { return "slow test perception"; }
};

MonitorConfig test_config() {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  c.faults.frame_deadline_ms = 150;
  c.faults.watchdog_ms = 100;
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
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (!frame) {
      stale = step.state == SafetyState::kFault && !step.faults.empty() &&
              step.faults[0].code == FaultCode::kFrameStale;
      stop = true;
    }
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
  perception.stall = 600ms;  // far past watchdog_ms = 100
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  const std::filesystem::path events_file =
      std::filesystem::temp_directory_path() / ("headloc_wd_" + std::to_string(::getpid()));
  std::filesystem::remove(events_file);
  EventLog events(events_file);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.events = &events;
  RunOptions ro;
  ro.lossless = true;
  std::atomic<int> state_during_stall{-1};
  std::thread reader([&] {
    modbus_t* ctx = modbus_new_tcp("127.0.0.1", modbus.port());
    modbus_set_slave(ctx, mo.unit_id);  // only the configured unit id is answered
    modbus_connect(ctx);
    // Poll until the stall is under way, then read the state register.
    for (int i = 0; i < 100 && perception.calls < 4; ++i) std::this_thread::sleep_for(5ms);
    std::this_thread::sleep_for(300ms);
    std::uint16_t reg = 0;
    if (modbus_read_registers(ctx, modbus_map::kState, 1, &reg) == 1) state_during_stall = reg;
    modbus_close(ctx);
    modbus_free(ctx);
  });
  const RunSummary s = run_monitor(monitor, source, perception, out, ro);
  reader.join();
  EXPECT_EQ(s.watchdog_trips, 1u);
  EXPECT_EQ(state_during_stall, 4) << "FAULT in the register while the pipeline was stuck";
  std::ifstream in(events_file);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(all.find("\"code\": \"watchdog\""), std::string::npos) << all;
  std::filesystem::remove(events_file);
}

}  // namespace
}  // namespace headloc
