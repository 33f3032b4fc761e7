// The run loop's parts, one at a time (runner.h uses them together): the Mailbox and the
// CaptureThread with reconnect, the Watchdog, and the OutputFanout.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "headloc/core/error.h"
#include "headloc/monitor/capture_thread.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/output_fanout.h"
#include "headloc/monitor/watchdog.h"
#include "noise_source.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;
using testing_sources::NoiseSource;
namespace fs = std::filesystem;

// Waits (bounded, 20 s: a loaded 2-core machine) until done() holds.
template <typename F>
bool wait_until(F done) {
  const auto end = std::chrono::steady_clock::now() + 20s;
  while (!done()) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

FrameRead frame_named(const std::string& name) {
  FrameRead r;
  r.status = ReadStatus::kFrame;
  r.frame.name = name;
  return r;
}

TEST(Mailbox, LiveTheNewestPairWinsAndTheOverwrittenAreCounted) {
  Mailbox box(false);
  std::atomic<bool> stop{false};
  ASSERT_TRUE(box.put(frame_named("1"), stop));
  ASSERT_TRUE(box.put(frame_named("2"), stop));  // does not wait
  EXPECT_EQ(box.overwritten(), 1u);
  const std::optional<FrameRead> got = box.take(0ms);
  ASSERT_TRUE(got);
  EXPECT_EQ(got->frame.name, "2");
  EXPECT_FALSE(box.take(0ms));
}

TEST(Mailbox, LosslessPutWaitsForTheTakeAndAnEndNeverReplacesAFrame) {
  for (const bool lossless : {true, false}) {
    Mailbox box(lossless);
    std::atomic<bool> stop{false};
    ASSERT_TRUE(box.put(frame_named("1"), stop));
    std::atomic<bool> second_in{false};
    FrameRead end;
    end.status = ReadStatus::kEnd;
    std::thread producer([&] {
      // Lossless: a frame waits; live: only the end waits (the frame before it must be taken).
      box.put(lossless ? frame_named("2") : std::move(end), stop);
      second_in = true;
    });
    const std::optional<FrameRead> first = box.take(20s);
    ASSERT_TRUE(first);
    EXPECT_EQ(first->frame.name, "1");
    const std::optional<FrameRead> second = box.take(20s);
    producer.join();
    ASSERT_TRUE(second);
    EXPECT_TRUE(second_in);
    if (lossless)
      EXPECT_EQ(second->frame.name, "2");
    else
      EXPECT_EQ(second->status, ReadStatus::kEnd);
    EXPECT_EQ(box.overwritten(), 0u);
  }
}

TEST(Mailbox, CloseReleasesAWaitingPut) {
  Mailbox box(true);
  std::atomic<bool> stop{false};
  ASSERT_TRUE(box.put(frame_named("1"), stop));
  std::atomic<int> result{-1};
  std::thread producer([&] { result = box.put(frame_named("2"), stop) ? 1 : 0; });
  box.close();
  producer.join();
  EXPECT_EQ(result, 0);
}

TEST(CaptureThread, ALostSourceIsReopenedWithBackoffAndEveryStepIsReported) {
  NoiseSource first(3, 0ms, ReadStatus::kLost);
  int attempts = 0;
  CaptureThread::Options o;
  o.lossless = true;
  o.reopen_min_s = 0.01;
  o.reopen_max_s = 0.04;
  o.reopen_source = [&]() -> std::unique_ptr<FrameSource> {
    if (++attempts < 3) throw Error("no such device");
    return std::make_unique<NoiseSource>(2, 0ms, ReadStatus::kEnd);
  };
  std::exception_ptr error;
  CaptureThread capture(first, o, [&](std::exception_ptr e) { error = e; });
  capture.start();
  std::vector<FrameRead> items;
  while (items.empty() || items.back().status != ReadStatus::kEnd) {
    std::optional<FrameRead> r = capture.take(20s);
    ASSERT_TRUE(r) << "nothing within 20 s after " << items.size() << " items";
    items.push_back(std::move(*r));
  }
  capture.stop();
  EXPECT_FALSE(error);
  // 3 frames, the loss, 2 frames of the reopened source, the end: nothing dropped (lossless).
  ASSERT_EQ(items.size(), 7u);
  EXPECT_EQ(items[3].status, ReadStatus::kLost);
  EXPECT_NE(items[3].message.find("No such device"), std::string::npos);
  const CameraHealth h = capture.health();
  EXPECT_FALSE(h.lost);
  EXPECT_EQ(h.losses, 1u);
  EXPECT_EQ(h.recoveries, 1u);
  EXPECT_EQ(h.reopen_failures, 2u);
  EXPECT_EQ(capture.stats().delivered, 5u);  // both sources' statistics
  const std::vector<CaptureEvent> events = capture.take_events();
  ASSERT_EQ(events.size(), 3u);  // failed attempts 1 and 2 (powers of two), then recovered
  EXPECT_EQ(events[0].name, "camera_reopen_failed");
  EXPECT_EQ(events[0].fields["attempt"], 1);
  EXPECT_EQ(events[0].fields["next_retry_s"], 0.02);  // doubling
  EXPECT_EQ(events[1].fields["attempt"], 2);
  EXPECT_EQ(events[1].fields["next_retry_s"], 0.04);  // capped at reopen_max_s
  EXPECT_EQ(events[2].name, "camera_recovered");
  EXPECT_EQ(events[2].fields["attempts"], 3);
  EXPECT_EQ(events[2].fields["source"], "noise test source");
  EXPECT_TRUE(capture.take_events().empty());
}

TEST(CaptureThread, WithoutReopeningTheLossIsTheLastItem) {
  NoiseSource first(2, 0ms, ReadStatus::kLost);
  CaptureThread::Options o;
  o.lossless = true;  // every frame (live, the newest would win)
  CaptureThread capture(first, o, [](std::exception_ptr) {});
  capture.start();
  int frames = 0;
  std::optional<FrameRead> r;
  while ((r = capture.take(20s)) && r->status == ReadStatus::kFrame) ++frames;
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, ReadStatus::kLost);
  EXPECT_EQ(frames, 2);
  EXPECT_TRUE(capture.health().lost);
  EXPECT_FALSE(capture.take(50ms));  // the thread has ended
}

struct WatchdogProbe {
  std::mutex m;
  std::vector<std::string> calls;
  std::atomic<int> trips{0}, steps{0}, forces{0}, healthy{0};
  bool step_succeeds = true;
};

Watchdog::Hooks probe_hooks(WatchdogProbe& p) {
  Watchdog::Hooks h;
  h.tripped = [&p](const Fault& f, std::uint64_t n) {
    EXPECT_EQ(f.code, FaultCode::kWatchdog);
    EXPECT_NE(f.detail.find("(watchdog_ms 40)"), std::string::npos) << f.detail;
    p.trips = static_cast<int>(n);
  };
  h.step = [&p](const Fault&, std::chrono::microseconds) {
    ++p.steps;
    return p.step_succeeds;
  };
  h.force = [&p] { ++p.forces; };
  h.healthy = [&p] { ++p.healthy; };
  return h;
}

TEST(Watchdog, ASilenceTripsOnceStepsOnceAndIsLatchedUntilAStepCarriesIt) {
  WatchdogProbe p;
  Watchdog w(40, "watchdog_ms", probe_hooks(p));
  EXPECT_EQ(w.period(), 10000us);
  w.start();
  ASSERT_TRUE(wait_until([&] { return p.steps > 0; }));
  std::this_thread::sleep_for(100ms);  // more silent periods: no second trip, no second step
  EXPECT_EQ(p.trips, 1);
  EXPECT_EQ(p.steps, 1);
  EXPECT_EQ(p.forces, 0);
  EXPECT_EQ(w.trips(), 1u);
  const std::optional<Fault> latch = w.take_latch();
  ASSERT_TRUE(latch);
  EXPECT_EQ(latch->code, FaultCode::kWatchdog);
  EXPECT_FALSE(w.take_latch());
  // Kicked: healthy again; silent again: a second trip.
  const int healthy_before = p.healthy;
  w.kick();
  ASSERT_TRUE(wait_until([&] { return p.healthy > healthy_before; }));
  ASSERT_TRUE(wait_until([&] { return p.trips == 2; }));
  w.stop();
  EXPECT_EQ(w.count_trip(), 3u);  // the replay clock's trips count with the thread's
}

TEST(Watchdog, AStepThatCannotBeMadeForcesFaultOnceAndIsRetried) {
  WatchdogProbe p;
  p.step_succeeds = false;
  Watchdog w(40, "watchdog_ms", probe_hooks(p));
  w.start();
  ASSERT_TRUE(wait_until([&] { return p.steps >= 3; }));
  w.stop();
  EXPECT_EQ(p.trips, 1);
  EXPECT_EQ(p.forces, 1);
}

TEST(Watchdog, AnExceptionOfAHookForcesFaultAndReachesTheErrorHook) {
  WatchdogProbe p;
  Watchdog::Hooks h = probe_hooks(p);
  h.step = [](const Fault&, std::chrono::microseconds) -> bool {
    throw std::runtime_error("hook failed");
  };
  std::mutex m;
  std::string error;
  h.error = [&](std::exception_ptr e) {
    try {
      std::rethrow_exception(e);
    } catch (const std::exception& x) {
      std::lock_guard<std::mutex> lock(m);
      error = x.what();
    }
  };
  Watchdog w(40, "watchdog_ms", h);
  w.start();
  ASSERT_TRUE(wait_until([&] { return p.forces > 0; }));
  w.stop();
  std::lock_guard<std::mutex> lock(m);
  EXPECT_EQ(error, "hook failed");
}

TEST(Watchdog, TheLimitIsChecked) {
  EXPECT_THROW(Watchdog(0, "watchdog_ms", {}), OptionError);
  EXPECT_THROW(Watchdog(-1, "watchdog_ms", {}), OptionError);
}

std::vector<std::string> lines_of(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

MonitorStep fault_step(const std::string& frame, std::uint64_t index) {
  MonitorStep s;
  s.frame = frame;
  s.index = index;
  s.t_s = 0.5;
  s.state = SafetyState::kFault;
  s.faults = {{FaultCode::kWatchdog, "pipeline silent"}};
  return s;
}

TEST(OutputFanout, StepsEventsAndTheFatalErrorReachTheLogsAsDocumented) {
  const fs::path dir = fs::temp_directory_path() / ("headloc_fanout_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  JsonLinesFile status(dir / "status.jsonl", true);
  EventLog events(dir / "events.jsonl");
  MonitorOutputs out;
  out.status_log = &status;
  out.events = &events;
  std::vector<std::string> hooked;
  OutputFanout fanout(out, [&](const MonitorStep& s, const StereoFrame* f) {
    hooked.push_back(s.frame + (f ? "+frame" : ""));
  });
  StereoFrame frame;
  MonitorStep s = fault_step("0001", 0);
  s.transition = StateTransition{SafetyState::kClear, SafetyState::kFault, "watchdog"};
  fanout.publish(s, &frame, false, [] { return false; });  // a frame: a status line
  fanout.publish(fault_step("", 1), nullptr, false, [] { return false; });     // frameless: none
  fanout.publish(fault_step("0002", 2), nullptr, true, [] { return false; });  // watchdog: one
  fanout.log_event(0.75, "camera_lost",
                   nlohmann::ordered_json{{"reason", "gone"}, {"reopen", true}});
  fanout.publish_fatal(fault_step("", 3), "disk full", 0.8, false);  // no lock: logs untouched
  fanout.publish_fatal(fault_step("", 4), "disk full", 0.9, true);
  EXPECT_EQ(fanout.state_changes(), 1u);
  EXPECT_EQ(hooked, (std::vector<std::string>{"0001+frame", "", "0002"}));
  const std::vector<std::string> st = lines_of(dir / "status.jsonl");
  ASSERT_EQ(st.size(), 3u);
  EXPECT_EQ(st[0],
            "{\"frame\": \"0001\", \"state\": \"FAULT\", \"nearest_m\": null, \"faults\": "
            "[\"watchdog\"]}");
  EXPECT_EQ(st[1].rfind("{\"frame\": \"0002\", \"state\": \"FAULT\"", 0), 0u) << st[1];
  EXPECT_EQ(st[2].rfind("{\"frame\": \"\", \"state\": \"FAULT\"", 0), 0u) << st[2];
  std::vector<nlohmann::ordered_json> ev;
  for (const std::string& l : lines_of(dir / "events.jsonl"))
    ev.push_back(nlohmann::ordered_json::parse(l));
  ASSERT_EQ(ev.size(), 4u);  // fault appeared, state, camera_lost, fatal
  EXPECT_EQ(ev[0]["event"], "fault");
  EXPECT_EQ(ev[1]["event"], "state");
  EXPECT_EQ(ev[1]["to"], "FAULT");
  EXPECT_EQ(ev[2]["event"], "camera_lost");
  EXPECT_EQ(ev[2]["t"], 0.75);
  EXPECT_EQ(ev[2]["reopen"], true);
  EXPECT_EQ(ev[3]["event"], "fatal");
  EXPECT_EQ(ev[3]["error"], "disk full");
  fs::remove_all(dir);
}

TEST(OutputFanout, MqttFaultMessagesHaveTheStateMessagesFields) {
  EXPECT_EQ(mqtt_fault_json(FaultCode::kWatchdog),
            "{\"state\": \"FAULT\", \"nearest_m\": null, \"faults\": [\"watchdog\"], \"frame\": "
            "\"\", \"t\": null}");
  MonitorStep s = fault_step("0003", 0);
  s.nearest_m = 1.2345;
  s.t_s = 2.0;
  EXPECT_EQ(mqtt_state_json(s),
            "{\"state\": \"FAULT\", \"nearest_m\": 1.235, \"faults\": [\"watchdog\"], \"frame\": "
            "\"0003\", \"t\": 2.0}");
}

}  // namespace
}  // namespace headloc
