// A camera unplugged mid-run, through the real V4L2 pair source on the fake device
// (tests/io/fake_v4l2.h): FAULT with the reason at the next step, the outputs fed meanwhile, the
// source reopened with backoff once the camera is back, frames flowing again, the events logged;
// and the FAULT cleared only the way the state machine allows (restart interlock).
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "../common/temp_dir.h"
#include "../io/fake_v4l2.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/runner.h"
#include "test_cell.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;
using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_v4l2::FakeV4l2;

constexpr const char* kLeft = "/dev/video0";
constexpr const char* kRight = "/dev/video2";

std::vector<std::uint8_t> noise_jpeg(std::uint64_t seed) {
  cv::Mat m(48, 64, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 30, 220);
  std::vector<std::uint8_t> bytes;
  cv::imencode(".jpg", m, bytes);
  return bytes;
}

class NoPeople : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override { return {}; }
  std::string describe() const override { return "nobody"; }
};

// Two fake cameras that deliver a pair every 10 ms while plugged in.
class FakeRig {
 public:
  FakeRig() : fake_(std::make_shared<FakeV4l2>()) {
    for (const char* p : {kLeft, kRight}) {
      fake_->add(p).width = 64;
      fake_->camera(p).height = 48;
    }
    pusher_ = std::thread([this] {
      std::uint32_t seq = 0;
      while (!stop_) {
        if (plugged_) {
          const std::int64_t t = steady_now_ns();
          fake_->push(kLeft, {noise_jpeg(2 * seq), t, seq});
          fake_->push(kRight, {noise_jpeg(2 * seq + 1), t, seq});
          ++seq;
        }
        std::this_thread::sleep_for(10ms);
      }
    });
  }
  ~FakeRig() {
    stop_ = true;
    pusher_.join();
  }
  std::unique_ptr<FrameSource> open() {
    ++opens_;
    V4l2PairOptions o;
    o.camera.width = 64;
    o.camera.height = 48;
    o.max_skew_ms = 5;
    return std::make_unique<V4l2PairSource>(kLeft, kRight, o, fake_);
  }
  void unplug() {
    plugged_ = false;
    fake_->set_unplugged(kRight, true);
  }
  void replug() {
    fake_->set_unplugged(kRight, false);
    plugged_ = true;
  }
  int opens() const { return opens_; }
  FakeV4l2& fake() { return *fake_; }

 private:
  std::shared_ptr<FakeV4l2> fake_;
  std::atomic<bool> plugged_{true}, stop_{false};
  std::atomic<int> opens_{0};
  std::thread pusher_;
};

MonitorConfig config(bool interlock, double hold_s = 0) {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = interlock;
  c.state_machine.hold_time_s = hold_s;
  c.faults.frame_deadline_ms = 150;
  c.faults.watchdog_ms = 1000;
  return c;
}

bool has_fault(const MonitorStep& s, FaultCode code) {
  for (const Fault& f : s.faults)
    if (f.code == code) return true;
  return false;
}

struct Observed {
  int frames_before_unplug = 0;
  int frames_between_unplug_and_fault = -1;  // processed frames after the unplug, before FAULT
  std::string lost_detail;
  SafetyState lost_state = SafetyState::kClear;
  int lost_steps = 0;           // steps while the camera was out
  bool fault_while_out = true;  // every one of them FAULT with camera_lost
  int frames_after_replug = 0;
  std::vector<SafetyState> states_after_replug;
};

// Runs until 10 frames flowed after the replug (bounded by a step limit).
// slow_frameless: each step without a frame takes this much longer (its outputs are slow), so
// that the outage lasts longer than its steps' deadlines add up to.
Observed unplug_and_replug(FakeRig& rig, bool interlock, const std::filesystem::path& events_file,
                           RunSummary& summary, double hold_s = 0,
                           std::chrono::milliseconds slow_frameless = 0ms, int out_steps = 4) {
  Monitor monitor(config(interlock, hold_s), test_rig(), std::nullopt);
  EventLog events(events_file);
  MonitorOutputs out;
  out.events = &events;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  ro.reopen_source = [&rig] { return rig.open(); };
  ro.reopen_min_s = 0.05;
  ro.reopen_max_s = 0.2;
  Observed o;
  enum { kRunning, kUnplugged, kReplugged } phase = kRunning;
  int steps = 0;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* frame) {
    if (++steps > 3000) stop = true;  // a bound, in case it never recovers
    switch (phase) {
      case kRunning:
        if (frame && ++o.frames_before_unplug == 10) {
          rig.unplug();
          phase = kUnplugged;
          o.frames_between_unplug_and_fault = 0;
        }
        break;
      case kUnplugged:
        if (frame && o.lost_steps == 0) {
          ++o.frames_between_unplug_and_fault;  // pairs already captured before the unplug
          break;
        }
        if (o.lost_steps == 0) {
          o.lost_state = step.state;
          o.lost_detail = step.faults.empty() ? "" : step.faults[0].detail;
        }
        ++o.lost_steps;
        o.fault_while_out = o.fault_while_out && !frame && step.state == SafetyState::kFault &&
                            has_fault(step, FaultCode::kCameraLost);
        if (!frame) std::this_thread::sleep_for(slow_frameless);
        if (o.lost_steps == out_steps) {  // the outputs went on for a while: plug it back in
          rig.replug();
          phase = kReplugged;
        }
        break;
      case kReplugged:
        if (!frame) break;  // until the source is reopened
        o.states_after_replug.push_back(step.state);
        if (++o.frames_after_replug == 10) stop = true;
        break;
    }
  };
  std::unique_ptr<FrameSource> first = rig.open();
  NoPeople perception;
  summary = run_monitor(monitor, *first, perception, out, ro);
  first.reset();
  return o;
}

std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::filesystem::path temp_file(const std::string& name) {
  static const std::filesystem::path dir = test::process_temp_dir("headloc_recovery");
  const auto p = dir / name;
  std::filesystem::remove(p);
  return p;
}

TEST(CameraRecovery, UnplugIsFaultAtOnceAndReplugBringsFramesBack) {
  FakeRig rig;
  const auto events_file = temp_file("plain");
  RunSummary s;
  const Observed o = unplug_and_replug(rig, false, events_file, s);
  EXPECT_EQ(s.end_reason, "stopped");
  // FAULT at the first step after the capture thread saw the loss: at most the pair in the
  // mailbox and the one being processed came before it.
  EXPECT_LE(o.frames_between_unplug_and_fault, 2);
  EXPECT_EQ(o.lost_state, SafetyState::kFault);
  EXPECT_NE(o.lost_detail.find("right camera /dev/video2"), std::string::npos) << o.lost_detail;
  EXPECT_EQ(o.lost_steps, 4);
  EXPECT_TRUE(o.fault_while_out) << "every step while the camera was out: FAULT, camera_lost";
  ASSERT_EQ(o.frames_after_replug, 10);
  EXPECT_EQ(o.states_after_replug.back(), SafetyState::kClear);  // no interlock, hold 0
  EXPECT_FALSE(s.camera_lost);
  EXPECT_EQ(s.camera_losses, 1u);
  EXPECT_EQ(s.camera_recoveries, 1u);
  EXPECT_GE(rig.opens(), 2);
  EXPECT_GE(s.source.delivered, 20u) << "statistics of both sources";
  EXPECT_EQ(rig.fake().open_fds(), 0) << "every device closed";
  const std::string events = read_text(events_file);
  EXPECT_NE(events.find("\"event\": \"camera_lost\", \"reason\": \"right camera /dev/video2"),
            std::string::npos)
      << events;
  EXPECT_NE(events.find("\"event\": \"camera_recovered\", \"attempts\": "), std::string::npos);
  EXPECT_NE(events.find("\"event\": \"camera_reopen_failed\", \"attempt\": 1, \"error\": "),
            std::string::npos)
      << "it tried while the camera was still out";
  EXPECT_NE(events.find("\"camera_losses\": 1, \"camera_recoveries\": 1"), std::string::npos);
  std::filesystem::remove(events_file);
}

// The hold time counts from the end of the outage in real time, however long the outage's steps
// took: monitor time never lags the clock, so the first frame after a long outage cannot look as
// if the hold time had passed.
TEST(CameraRecovery, TheHoldTimeStartsWhenTheCameraIsBackEvenAfterSlowOutageSteps) {
  FakeRig rig;
  const auto events_file = temp_file("hold");
  RunSummary s;
  // 8 steps while out, each 150 ms of deadline + 150 ms of slow outputs: 1.2 s behind the clock
  // if monitor time only added the deadlines; the hold time is 0.6 s.
  const Observed o = unplug_and_replug(rig, false, events_file, s, 0.6, 150ms, 8);
  ASSERT_EQ(o.frames_after_replug, 10);  // 10 pairs 10 ms apart: well within the hold time
  for (const SafetyState st : o.states_after_replug) EXPECT_EQ(st, SafetyState::kFault);
  std::filesystem::remove(events_file);
}

TEST(CameraRecovery, WithTheInterlockTheRecoveredMonitorWaitsInStopForAReset) {
  FakeRig rig;
  const auto events_file = temp_file("interlock");
  RunSummary s;
  const Observed o = unplug_and_replug(rig, true, events_file, s);
  ASSERT_EQ(o.frames_after_replug, 10);
  // The camera is back and nobody is in the cell, but leaving FAULT needs a reset: never less
  // strict than STOP without one.
  for (const SafetyState st : o.states_after_replug)
    EXPECT_GE(strictness(st), strictness(SafetyState::kStop)) << st;
  EXPECT_EQ(o.states_after_replug.back(), SafetyState::kStop);
  EXPECT_EQ(s.camera_recoveries, 1u);
  std::filesystem::remove(events_file);
}

TEST(CameraRecovery, WithoutReopeningALostCameraEndsTheRun) {
  FakeRig rig;
  Monitor monitor(config(false), test_rig(), std::nullopt);
  std::unique_ptr<FrameSource> source = rig.open();
  RunOptions ro;  // no reopen_source: --exit-on-camera-loss
  int frames = 0;
  ro.on_step = [&](const MonitorStep&, const StereoFrame* f) {
    if (f && ++frames == 5) rig.unplug();
  };
  NoPeople perception;
  const RunSummary s = run_monitor(monitor, *source, perception, {}, ro);
  EXPECT_TRUE(s.camera_lost);
  EXPECT_NE(s.end_reason.find("camera lost: right camera /dev/video2"), std::string::npos)
      << s.end_reason;
  EXPECT_EQ(s.final_state, SafetyState::kFault);
  EXPECT_EQ(s.camera_losses, 1u);
  EXPECT_EQ(s.camera_recoveries, 0u);
}

TEST(CameraRecovery, ReopenOptionsAreChecked) {
  RunOptions ro;
  ro.reopen_min_s = 0;
  EXPECT_THROW(ro.validate(), Error);
  ro.reopen_min_s = 6;
  ro.reopen_max_s = 5;
  EXPECT_THROW(ro.validate(), Error);
  ro.reopen_min_s = 0.5;
  EXPECT_NO_THROW(ro.validate());
}

}  // namespace
}  // namespace headloc
