// Background re-learning on command through the run loop: a real libmodbus client pressing coil 9,
// a real mosquitto broker carrying <prefix>/command, and a raised SIGUSR2. Each request is in the
// event log with who asked, every step while it learns is FAULT with background_relearn, and the
// learned background is written to the configured file and reads back.
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <mosquitto.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "../common/temp_dir.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"
#include "test_servers.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_servers::Broker;
using testing_servers::free_port;
using testing_servers::wait_for;
using testing_sources::NoiseSource;

constexpr int kLearnFrames = 6;
constexpr float kWallDisparityPx = 5;
constexpr auto kWait = 30s;  // generous: a loaded 2-core machine

// A flat wall at 5 px everywhere: a background the learner can take from any frame.
class WallPerception : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame& f, const SearchPlan&) override {
    PerceptionResult r;
    r.disparity = cv::Mat(f.left.size(), CV_32F, cv::Scalar(kWallDisparityPx));
    return r;
  }
  std::string describe() const override { return "flat wall"; }
};

fs::path temp_dir(const std::string& name) {
  return test::process_temp_dir("headloc_relearn_" + name);
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The run loop on an endless noise source, in a thread, with the steps kept for the checks.
class RelearnRun {
 public:
  RelearnRun(const std::string& name, MonitorOutputs outputs,
             std::atomic<bool>* relearn_flag = nullptr)
      : dir_(temp_dir(name)), events_(dir_ / "events.jsonl"), monitor_(config(), test_rig(), {}) {
    outputs.events = &events_;
    options_.stop = &stop_;
    options_.relearn_request = relearn_flag;
    options_.background_path = dir_ / "background.yml";
    options_.on_step = [this](const MonitorStep& s, const StereoFrame* frame) {
      if (!frame) return;
      std::lock_guard<std::mutex> lock(mutex_);
      steps_.push_back(s);
    };
    thread_ = std::thread([this, outputs] {
      NoiseSource source(NoiseSource::kEndless, 5ms);
      WallPerception perception;
      run_monitor(monitor_, source, perception, outputs, options_);
    });
  }
  ~RelearnRun() {
    stop_ = true;
    thread_.join();
  }
  static MonitorConfig config() {
    MonitorConfig c = one_zone_config();
    c.state_machine.restart_interlock = false;
    c.state_machine.hold_time_s = 0;
    c.presence.learn_frames = kLearnFrames;
    c.presence.stride = 4;
    return c;
  }
  std::vector<MonitorStep> steps() {
    std::lock_guard<std::mutex> lock(mutex_);
    return steps_;
  }
  bool wait_frames(std::size_t n) {
    return wait_for([&] { return steps().size() >= n; }, kWait);
  }
  // The index in steps() of the first step whose relearn status is status (-1: none in time).
  int wait_relearn(const std::string& status) {
    int found = -1;
    wait_for(
        [&] {
          const std::vector<MonitorStep> s = steps();
          for (std::size_t i = 0; i < s.size(); ++i)
            if (s[i].relearn && s[i].relearn->status == status) {
              found = static_cast<int>(i);
              return true;
            }
          return false;
        },
        kWait);
    return found;
  }
  // Checks a whole re-learning asked by a source starting with source_prefix.
  void expect_relearn(const std::string& source_prefix) {
    const int started = wait_relearn("started");
    ASSERT_GE(started, 0) << "no re-learning started";
    const int finished = wait_relearn("finished");
    ASSERT_GT(finished, started);
    const std::vector<MonitorStep> s = steps();
    EXPECT_EQ(s[started].relearn->source.rfind(source_prefix, 0), 0u) << s[started].relearn->source;
    EXPECT_EQ(finished - started, kLearnFrames - 1) << "one frame learned per step";
    for (int i = started; i < finished; ++i) {
      EXPECT_EQ(s[i].state, SafetyState::kFault) << "step " << i << " while learning";
      EXPECT_TRUE(fault_bits(s[i].faults) &
                  static_cast<std::uint32_t>(FaultCode::kBackgroundRelearn));
    }
    ASSERT_TRUE(s[finished].learned_background);
    EXPECT_FALSE(fault_bits(s[finished].faults) &
                 static_cast<std::uint32_t>(FaultCode::kBackgroundRelearn));
    // Written and read back.
    ASSERT_TRUE(wait_for([&] { return fs::exists(options_.background_path); }, kWait));
    const BackgroundModel bg = read_background(options_.background_path);
    EXPECT_EQ(bg.frames, kLearnFrames);
    EXPECT_EQ(bg.image_size, test_rig().image_size);
    EXPECT_FLOAT_EQ(bg.disparity.at<float>(3, 3), kWallDisparityPx);
    // The event log names who asked, and the outcome.
    ASSERT_TRUE(wait_for(
        [&] {
          const std::string log = read_text(dir_ / "events.jsonl");
          return log.find("\"status\": \"finished\"") != std::string::npos;
        },
        kWait));
    const std::string log = read_text(dir_ / "events.jsonl");
    EXPECT_NE(log.find("\"event\": \"background_relearn\", \"status\": \"requested\", "
                       "\"source\": \"" +
                       source_prefix),
              std::string::npos)
        << log;
  }

 private:
  fs::path dir_;
  EventLog events_;
  Monitor monitor_;
  RunOptions options_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<MonitorStep> steps_;
  std::thread thread_;
};

TEST(Relearn, ModbusCoil9PressedAndReleasedRelearnsTheBackground) {
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer server(mo);
  MonitorOutputs out;
  out.modbus = &server;
  RelearnRun run("modbus", out);
  ASSERT_TRUE(run.wait_frames(3));
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_NE(ctx, nullptr);
  modbus_set_slave(ctx, 1);  // the unit id served
  ASSERT_EQ(modbus_connect(ctx), 0) << modbus_strerror(errno);
  ASSERT_EQ(modbus_write_bit(ctx, modbus_map::kCoilRelearn, 1), 1) << modbus_strerror(errno);
  ASSERT_EQ(modbus_write_bit(ctx, modbus_map::kCoilRelearn, 0), 1) << modbus_strerror(errno);
  // Coil 10 is not writable.
  EXPECT_EQ(modbus_write_bit(ctx, modbus_map::kCoilRelearn + 1, 1), -1);
  modbus_close(ctx);
  modbus_free(ctx);
  run.expect_relearn("modbus 127.0.0.1:");
  EXPECT_EQ(server.stats().relearns, 1u);
  EXPECT_EQ(server.stats().resets, 0u) << "coil 9 is not the reset";
}

// Publishes payload on topic with libmosquitto (connect, publish QoS 1, wait for the PUBACK).
bool publish(int port, const std::string& topic, const std::string& payload, bool retain) {
  mosquitto* m = mosquitto_new(nullptr, true, nullptr);
  std::atomic<bool> acked{false};
  mosquitto_user_data_set(m, &acked);
  mosquitto_publish_callback_set(
      m, [](mosquitto*, void* flag, int) { static_cast<std::atomic<bool>*>(flag)->store(true); });
  bool ok = mosquitto_connect(m, "127.0.0.1", port, 10) == MOSQ_ERR_SUCCESS &&
            mosquitto_publish(m, nullptr, topic.c_str(), static_cast<int>(payload.size()),
                              payload.data(), 1, retain) == MOSQ_ERR_SUCCESS;
  for (int i = 0; ok && !acked && i < 200; ++i) mosquitto_loop(m, 50, 1);
  ok = ok && acked;
  mosquitto_disconnect(m);
  mosquitto_destroy(m);
  return ok;
}

TEST(Relearn, MqttCommandRelearnsTheBackgroundAndARetainedOneIsIgnored) {
  mosquitto_lib_init();
  const int port = free_port();
  Broker broker(port);
  ASSERT_TRUE(broker.ready());
  const std::string prefix = "headloc/relearn_test";
  // A retained command on the broker before the monitor connects: delivered with the retain flag
  // on subscription, it must not re-learn (it would on every reconnect).
  ASSERT_TRUE(publish(port, prefix + "/command", "relearn_background", true));
  MqttOptions mo;
  mo.port = port;
  mo.topic_prefix = prefix;
  MqttPublisher mqtt(mo);
  MonitorOutputs out;
  out.mqtt = &mqtt;
  RelearnRun run("mqtt", out);
  ASSERT_TRUE(wait_for([&] { return mqtt.bad_commands() >= 1; }, kWait)) << "retained not seen";
  ASSERT_TRUE(publish(port, prefix + "/command", "", true));  // clears the retained message
  ASSERT_TRUE(publish(port, prefix + "/command", "shutdown", false));
  ASSERT_TRUE(wait_for([&] { return mqtt.bad_commands() >= 2; }, kWait));
  EXPECT_EQ(mqtt.commands(), 0u);
  ASSERT_TRUE(publish(port, prefix + "/command", "relearn_background", false));
  run.expect_relearn("mqtt");
  EXPECT_EQ(mqtt.commands(), 1u);
  for (const MonitorStep& s : run.steps())
    if (s.relearn && s.relearn->status == "started") {
      EXPECT_EQ(s.relearn->source, "mqtt");
    }
  mosquitto_lib_cleanup();
}

// SIGUSR2 as the program takes it (apps/headloc-monitor/main.cc sets the run's relearn flag from
// its signal thread); here a handler sets the flag.
std::atomic<bool> g_relearn_flag{false};

TEST(Relearn, ARaisedSignalRelearnsTheBackground) {
  struct sigaction sa {};
  sa.sa_handler = [](int) { g_relearn_flag = true; };
  sigemptyset(&sa.sa_mask);
  struct sigaction old {};
  ASSERT_EQ(sigaction(SIGUSR2, &sa, &old), 0);
  {
    RelearnRun run("signal", {}, &g_relearn_flag);
    ASSERT_TRUE(run.wait_frames(3));
    ASSERT_EQ(std::raise(SIGUSR2), 0);
    run.expect_relearn("signal");
    EXPECT_FALSE(g_relearn_flag) << "the run clears the flag";
  }
  sigaction(SIGUSR2, &old, nullptr);
}

}  // namespace
}  // namespace headloc
