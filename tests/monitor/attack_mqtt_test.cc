// Attack: the MQTT broker vanishes (SIGKILL) while the monitor runs, and comes back. The frame loop
// must never wait for the network, the publisher must reconnect, and the broker must end up
// retaining the NEWEST state (a stale one resent from the lost connection must not win).
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "headloc/monitor/mqtt_publisher.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"
#include "test_servers.h"

namespace headloc {
namespace {

using namespace testing_servers;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

MqttOptions attack_mqtt_options(int port) {
  MqttOptions o;
  o.port = port;
  o.topic_prefix = "attack/cell" + std::to_string(port);
  o.reconnect_min_s = 1;
  o.reconnect_max_s = 1;
  o.keepalive_s = 5;
  return o;
}

// The broker hangs (SIGSTOP) right after the monitor published CLEAR, so that message is on the
// wire but never acknowledged; then the broker is killed (SIGKILL). While it is away the state
// becomes STOP. On return libmosquitto resends the unacknowledged CLEAR: the broker must still
// end up retaining STOP. Publishing never blocks meanwhile (worst call measured).
TEST(AttackMqtt, KilledBrokerNeverBlocksPublishingAndTheNewestStateIsRetainedOnReturn) {
  const int port = free_port();
  auto broker = std::make_unique<Broker>(port);
  ASSERT_TRUE(broker->ready());
  MqttPublisher pub(attack_mqtt_options(port));
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s));
  {
    Subscriber sub(port, pub.options().topic_prefix + "/#");
    ASSERT_TRUE(sub.wait_subscribed(30s));
    pub.publish_state("{\"state\": \"STOP\", \"n\": 1}");
    ASSERT_TRUE(sub.wait_last("/state", "\"n\": 1", 30s));
  }
  broker->freeze();
  pub.publish_state("{\"state\": \"CLEAR\", \"n\": 2}");  // sent, never acknowledged
  // Let the network thread put it on the wire (it does so within one loop turn, 50 ms; a loaded
  // machine gets far more): bounded, and the outcome does not depend on it.
  std::this_thread::sleep_for(300ms);
  broker->kill_now();
  ASSERT_TRUE(wait_for([&] { return !pub.connected(); }, 30s));

  // The broker is gone: 300 state and event publications, 2 ms apart, none may wait.
  std::chrono::nanoseconds worst{0};
  for (int i = 0; i < 300; ++i) {
    const auto t0 = Clock::now();
    pub.publish_state("{\"state\": \"STOP\", \"n\": 3}");
    pub.publish_event("{\"event\": \"x\"}");
    worst = std::max(worst, Clock::now() - t0);
    std::this_thread::sleep_for(2ms);
  }
  EXPECT_LT(worst, 20ms);
  std::printf(
      "[ measured ] worst publish_state()+publish_event() with the broker killed: %.3f ms\n",
      std::chrono::duration<double, std::milli>(worst).count());
  EXPECT_GE(pub.dropped_events(), 300u);

  broker = std::make_unique<Broker>(port);  // back, without the old retained message
  ASSERT_TRUE(broker->ready());
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s));
  EXPECT_GE(pub.connects(), 2u);
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_subscribed(30s));
  Message m;
  const bool newest = sub.wait_last("/state", "\"n\": 3", 30s, &m);
  if (!newest) sub.last_message("/state", &m);
  ASSERT_TRUE(newest) << "the newest state (STOP, n 3) must be the last /state message; last: "
                      << m.payload;
  // Give a stale resend every chance to arrive after it (it would come within milliseconds), then
  // check what a newcomer gets: the retained state.
  std::this_thread::sleep_for(500ms);
  Subscriber late(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(late.wait_subscribed(30s));
  ASSERT_TRUE(late.wait_message("/state", "", 30s, &m));
  EXPECT_TRUE(m.retained);
  EXPECT_NE(m.payload.find("\"n\": 3"), std::string::npos) << "retained: " << m.payload;
  ASSERT_TRUE(late.wait_message("/online", "true", 30s));
}

class Nobody : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override { return {}; }
  std::string describe() const override { return "nobody"; }
};

// The whole monitor runs (10 ms frames) while its broker is killed and restarted: every frame is
// still processed on time, every step is at least STOP (the start's FAULT with the interlock on and
// no reset), and once the broker is back it retains the monitor's current state.
TEST(AttackMqtt, MonitorKeepsItsFramesFlowingWhileTheBrokerIsKilledAndRestarted) {
  const int port = free_port();
  auto broker = std::make_unique<Broker>(port);
  ASSERT_TRUE(broker->ready());
  MqttPublisher pub(attack_mqtt_options(port));
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s));

  Monitor monitor(testing_cell::one_zone_config(), testing_cell::test_rig(), std::nullopt);
  MonitorOutputs out;
  out.mqtt = &pub;
  std::atomic<bool> stop{false};
  std::atomic<int> frames{0};
  std::mutex mutex;
  std::vector<Clock::time_point> step_times;
  std::vector<SafetyState> states;
  RunOptions ro;
  ro.stop = &stop;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* f) {
    if (!f) return;
    std::lock_guard<std::mutex> lock(mutex);
    step_times.push_back(Clock::now());
    states.push_back(step.state);
    ++frames;
  };
  testing_sources::NoiseSource source(testing_sources::NoiseSource::kEndless, 10ms);
  Nobody perception;
  std::thread run([&] { run_monitor(monitor, source, perception, out, ro); });
  auto frames_pass = [&](int n) {
    const int target = frames + n;
    return wait_for([&] { return frames >= target; }, 60s);
  };

  const bool warmed = frames_pass(20);
  std::size_t outage_begin = 0, outage_end = 0;
  bool in_outage = false, back = false;
  if (warmed) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      outage_begin = step_times.size();
    }
    broker->kill_now();
    in_outage = wait_for([&] { return !pub.connected(); }, 30s) && frames_pass(100);
    {
      std::lock_guard<std::mutex> lock(mutex);
      outage_end = step_times.size();
    }
    broker = std::make_unique<Broker>(port);
    back = broker->ready() && wait_for([&] { return pub.connected(); }, 30s) && frames_pass(20);
  }
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  const bool subscribed = sub.wait_subscribed(30s);
  Message m;
  const bool got_state = subscribed && sub.wait_message("/state", "", 30s, &m);
  stop = true;
  run.join();
  ASSERT_TRUE(warmed);
  ASSERT_TRUE(in_outage);
  ASSERT_TRUE(back);
  ASSERT_TRUE(got_state);

  std::lock_guard<std::mutex> lock(mutex);
  // Never less strict than the truth: nobody reset the interlock, so every step is STOP or FAULT.
  for (std::size_t i = 0; i < states.size(); ++i)
    ASSERT_TRUE(states[i] == SafetyState::kStop || states[i] == SafetyState::kFault)
        << "step " << i << ": " << to_string(states[i]);
  // The frames kept flowing while the broker was gone: the largest gap between two steps.
  Clock::duration gap{0};
  for (std::size_t i = std::max<std::size_t>(outage_begin, 1); i < outage_end; ++i)
    gap = std::max(gap, step_times[i] - step_times[i - 1]);
  std::printf("[ measured ] %zu steps during the outage, largest gap %.1f ms (10 ms frames)\n",
              outage_end - outage_begin, std::chrono::duration<double, std::milli>(gap).count());
  EXPECT_LT(gap, 1s);  // a frame deadline is 250 ms in the deploy example; this is load headroom
  // The broker retains the monitor's current state.
  EXPECT_TRUE(m.retained);
  EXPECT_NE(
      m.payload.find(std::string("\"state\": \"") + std::string(to_string(states.back())) + "\""),
      std::string::npos)
      << m.payload;
}

}  // namespace
}  // namespace headloc
