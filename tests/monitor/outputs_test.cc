#include <gtest/gtest.h>
#include <modbus/modbus.h>

#include <chrono>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <regex>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/modbus_server.h"
#include "headloc/monitor/mqtt_publisher.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"
#include "test_servers.h"

namespace headloc {
namespace {

using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_sources::NoiseSource;

using namespace testing_servers;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  fs::path p =
      fs::temp_directory_path() / ("headloc_outputs_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

std::vector<std::string> read_lines(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

MonitorStep sample_step() {
  MonitorStep s;
  s.frame = "0007";
  s.t_s = 0.233;
  s.state = SafetyState::kStop;
  s.nearest_m = 0.84;
  s.faults = {{FaultCode::kRightBlack, "right image black: mean grey 0 < 12"}};
  PersonStatus p;
  p.track_id = 3;
  p.p_left = {0.1, 0.2, 2.5};
  p.distance_m = 0.84;
  p.zone = "danger";
  s.people.push_back(p);
  s.transition =
      StateTransition{SafetyState::kSlow, SafetyState::kStop, "track 3 at 0.84 m in \"danger\""};
  s.tracks_born = {3};
  return s;
}

TEST(StatusLine, HasExactlyTheDocumentedShape) {
  MonitorStep s = sample_step();
  EXPECT_EQ(status_line(s),
            "{\"frame\": \"0007\", \"state\": \"STOP\", \"nearest_m\": 0.84, \"faults\": "
            "[\"right_black\"]}");
  s.nearest_m.reset();
  s.faults.clear();
  s.state = SafetyState::kClear;
  EXPECT_EQ(status_line(s),
            "{\"frame\": \"0007\", \"state\": \"CLEAR\", \"nearest_m\": null, \"faults\": []}");
}

TEST(EventLog, EveryLineIsOnDiskWhenTheCallReturns) {
  const fs::path dir = temp_dir("events");
  const fs::path file = dir / "events.jsonl";
  {
    EventLog log(file);
    log.log_step(sample_step());
    // Read back while the log is still open: flushed per line, so a crash now loses nothing.
    const auto lines = read_lines(file);
    ASSERT_EQ(lines.size(), 3u);  // fault appeared, track born, state change
    EXPECT_NE(lines[0].find("\"event\": \"fault\""), std::string::npos) << lines[0];
    EXPECT_NE(lines[0].find("\"active\": true"), std::string::npos);
    EXPECT_NE(lines[1].find("\"action\": \"born\""), std::string::npos) << lines[1];
    EXPECT_NE(lines[2].find("\"from\": \"SLOW\", \"to\": \"STOP\""), std::string::npos) << lines[2];
    EXPECT_NE(lines[2].find("\\\"danger\\\""), std::string::npos) << "quotes escaped: " << lines[2];
    EXPECT_NE(lines[2].find("\"track\": 3"), std::string::npos);
    MonitorStep clear;
    clear.frame = "0008";
    log.log_step(clear);  // the fault clears
    const auto after = read_lines(file);
    ASSERT_EQ(after.size(), 4u);
    EXPECT_NE(after[3].find("\"active\": false"), std::string::npos) << after[3];
  }
  // Appends on reopen (a restarted service keeps its history).
  {
    EventLog log(file);
    log.log(1.0, "start", "");
  }
  EXPECT_EQ(read_lines(file).size(), 5u);
  EXPECT_THROW(EventLog log2(dir / "missing" / "x.jsonl"), FileError);
  fs::remove_all(dir);
}

TEST(EventLog, EveryLineReadsBackWithTheMonotonicAndTheWallTime) {
  const fs::path dir = temp_dir("events_wall");
  const fs::path file = dir / "events.jsonl";
  const auto before = std::chrono::system_clock::now();
  {
    EventLog log(file);
    log.log(0.5, "start", nlohmann::ordered_json{{"source", "replay x"}, {"n", 3}});
    log.log_step(sample_step());
    log.log(2.0, "custom", "\"a\": 1, \"b\": [true, null]");
    EXPECT_THROW(log.log(2.0, "bad", "\"a\": "), Error);
  }
  const auto after = std::chrono::system_clock::now();
  const std::vector<std::string> lines = read_lines(file);
  ASSERT_EQ(lines.size(), 5u);
  const std::regex iso(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z)");
  for (const std::string& l : lines) {
    const nlohmann::ordered_json j = nlohmann::ordered_json::parse(l);
    // "t" first, "wall" second, "event" third: the documented order.
    auto it = j.begin();
    ASSERT_EQ(it.key(), "t") << l;
    ASSERT_EQ((++it).key(), "wall") << l;
    ASSERT_EQ((++it).key(), "event") << l;
    const std::string wall = j["wall"];
    ASSERT_TRUE(std::regex_match(wall, iso)) << wall;
    // Within the seconds the test ran (UTC).
    std::tm tm{};
    ASSERT_NE(strptime(wall.c_str(), "%Y-%m-%dT%H:%M:%S", &tm), nullptr);
    const auto at = std::chrono::system_clock::from_time_t(timegm(&tm));
    EXPECT_GE(at, std::chrono::floor<std::chrono::seconds>(before));
    EXPECT_LE(at, after);
  }
  const auto start = nlohmann::ordered_json::parse(lines[0]);
  EXPECT_EQ(start["t"], 0.5);
  EXPECT_EQ(start["source"], "replay x");
  const auto custom = nlohmann::ordered_json::parse(lines[4]);
  EXPECT_EQ(custom["b"], nlohmann::ordered_json::parse("[true, null]"));
  fs::remove_all(dir);
}

TEST(EventLog, WallTimeIsIso8601UtcWithMilliseconds) {
  EXPECT_EQ(iso8601_utc({1797454984, 123999999}), "2026-12-16T21:03:04.123Z");
  EXPECT_EQ(iso8601_utc({0, 0}), "1970-01-01T00:00:00.000Z");
}

TEST(Json, TextHasTheDocumentedSeparatorsAndRoundedNumbers) {
  EXPECT_EQ(json_text(nlohmann::ordered_json{
                {"b", 1}, {"a", {1.5, nullptr, "x"}}, {"o", {{"k", false}}}}),
            "{\"b\": 1, \"a\": [1.5, null, \"x\"], \"o\": {\"k\": false}}");
  EXPECT_EQ(json_text(json_of(std::optional<double>(1.23456))), "1.235");
  EXPECT_EQ(json_text(json_of(std::optional<double>())), "null");
  EXPECT_EQ(json_text(nlohmann::ordered_json(std::string("bad \xff utf-8"))),
            "\"bad \xef\xbf\xbd utf-8\"");
}

TEST(Json, EscapesControlCharacters) {
  EXPECT_EQ(json_string("a\"b\\c\n\x01"), "\"a\\\"b\\\\c\\n\\u0001\"");
  EXPECT_EQ(json_number(std::numeric_limits<double>::infinity()), "null");
  EXPECT_EQ(json_number(1.23456, 2), "1.23");
}

ModbusOptions loopback_modbus() {
  ModbusOptions o;
  o.port = 0;  // any free port
  return o;
}

TEST(ModbusServer, MbpollReadsTheDocumentedRegisters) {
  ModbusServer server(loopback_modbus());
  ASSERT_GT(server.port(), 0);
  ModbusSnapshot s;
  s.state = SafetyState::kSlow;
  s.nearest_m = 1.234;
  s.faults = static_cast<std::uint32_t>(FaultCode::kSkew);
  s.people = 2;
  server.update(s);
  s.state = SafetyState::kStop;
  s.awaiting_reset = true;  // STOP waiting for the reset: register 5
  server.update(s);
  std::string out;
  const int rc = run_command("mbpoll -m tcp -a 1 -r 1 -c 7 -t 4 -1 -o 2 -p " +
                                 std::to_string(server.port()) + " 127.0.0.1",
                             &out);
  ASSERT_EQ(rc, 0) << out;
  const std::regex line(R"(\[(\d+)\]:\s+(-?\d+))");
  std::map<int, int> regs;
  for (std::sregex_iterator it(out.begin(), out.end(), line), end; it != end; ++it)
    regs[std::stoi((*it)[1])] = std::stoi((*it)[2]);
  ASSERT_EQ(regs.size(), 7u) << out;
  EXPECT_EQ(regs[1], 3);     // state STOP
  EXPECT_EQ(regs[2], 1234);  // nearest mm
  EXPECT_EQ(regs[3], 4);     // skew bit
  EXPECT_EQ(regs[4], 2);     // heartbeat after two updates
  EXPECT_EQ(regs[5], 0);     // fault bits 16..31
  EXPECT_EQ(regs[6], 1);     // waiting for the reset
  EXPECT_EQ(regs[7], 2);     // people
}

TEST(ModbusServer, CoilsResetAndRefusedWrites) {
  ModbusServer server(loopback_modbus());
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_NE(ctx, nullptr);
  modbus_set_slave(ctx, 1);  // libmodbus sends unit id 255 by default; only 1 is answered
  ASSERT_EQ(modbus_connect(ctx), 0);
  std::uint8_t coils[4] = {};
  // Starts in FAULT: stop 1, slow 1, warning 1, run permit 0.
  ASSERT_EQ(modbus_read_bits(ctx, 0, 4, coils), 4);
  EXPECT_EQ(coils[0], 1);
  EXPECT_EQ(coils[3], 0);
  ModbusSnapshot s;
  s.state = SafetyState::kWarning;
  server.update(s);
  ASSERT_EQ(modbus_read_bits(ctx, 0, 4, coils), 4);
  EXPECT_EQ(coils[0], 0);
  EXPECT_EQ(coils[1], 0);
  EXPECT_EQ(coils[2], 1);
  EXPECT_EQ(coils[3], 1);
  std::uint16_t reg = 0;
  ASSERT_EQ(modbus_read_registers(ctx, modbus_map::kNearestMm, 1, &reg), 1);
  EXPECT_EQ(reg, modbus_map::kNobody);
  // The PLC may write the reset coil, and nothing else; a reset is a press and a release.
  EXPECT_FALSE(server.take_reset_request());
  ASSERT_EQ(modbus_write_bit(ctx, modbus_map::kCoilReset, 1), 1);
  EXPECT_FALSE(server.take_reset_request()) << "pressed, not released yet";
  std::uint8_t reset_coil = 0;
  ASSERT_EQ(modbus_read_bits(ctx, modbus_map::kCoilReset, 1, &reset_coil), 1);
  EXPECT_EQ(reset_coil, 1);
  ASSERT_EQ(modbus_write_bit(ctx, modbus_map::kCoilReset, 0), 1);
  EXPECT_TRUE(server.take_reset_request());
  EXPECT_FALSE(server.take_reset_request());
  EXPECT_EQ(modbus_write_register(ctx, modbus_map::kState, 0), -1);
  EXPECT_EQ(errno, EMBXILADD);  // function 6 writes registers 10 and 11 only
  EXPECT_EQ(modbus_write_bit(ctx, modbus_map::kCoilStop, 0), -1);
  EXPECT_EQ(errno, EMBXILADD);  // only coil 8 is writable
  ASSERT_EQ(modbus_read_registers(ctx, modbus_map::kState, 1, &reg), 1);
  EXPECT_EQ(reg, 1);  // still WARNING
  server.force_fault(static_cast<std::uint32_t>(FaultCode::kWatchdog));
  ASSERT_EQ(modbus_read_registers(ctx, modbus_map::kState, 1, &reg), 1);
  EXPECT_EQ(reg, 4);
  modbus_close(ctx);
  modbus_free(ctx);
}

// Dynamic separation: the PLC writes the robot speed (register 10, mm/s) and its heartbeat
// (register 11) with mbpoll, as a PLC would: function 16 for both at once, function 6 for one.
// Nothing counts until both were written; they read back as written; nothing else is writable.
TEST(ModbusServer, MbpollWritesTheRobotSpeedAndHeartbeat) {
  ModbusServer server(loopback_modbus());
  const std::string mbpoll = "mbpoll -m tcp -a 1 -t 4 -1 -o 2 -p " + std::to_string(server.port());
  std::string out;
  EXPECT_FALSE(server.robot_registers()) << "nothing written yet";
  // One register (function 6): the speed alone is not yet a reading (no heartbeat).
  ASSERT_EQ(run_command(mbpoll + " -r 11 127.0.0.1 700", &out), 0) << out;
  EXPECT_FALSE(server.robot_registers()) << "a speed without a heartbeat";
  // Both at once (function 16), 1-based -r 11 = addresses 10 and 11.
  ASSERT_EQ(run_command(mbpoll + " -r 11 127.0.0.1 1000 41", &out), 0) << out;
  std::optional<RobotRegisters> r = server.robot_registers();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->speed_mm_s, 1000);
  EXPECT_EQ(r->heartbeat, 41);
  // The heartbeat alone (function 6).
  ASSERT_EQ(run_command(mbpoll + " -r 12 127.0.0.1 42", &out), 0) << out;
  r = server.robot_registers();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->speed_mm_s, 1000);
  EXPECT_EQ(r->heartbeat, 42);
  EXPECT_EQ(server.stats().robot_writes, 3u);
  // They read back as written (function 3), beside the monitor's own registers.
  ASSERT_EQ(run_command(mbpoll + " -r 11 -c 2 127.0.0.1", &out), 0) << out;
  EXPECT_NE(out.find("[11]: \t1000"), std::string::npos) << out;
  EXPECT_NE(out.find("[12]: \t42"), std::string::npos) << out;
  // Any other register, or a write reaching past 11, is refused with exception 2 and writes
  // nothing.
  for (const std::string& bad :
       {std::string(" -r 1 127.0.0.1 0"), std::string(" -r 10 127.0.0.1 5 6"),
        std::string(" -r 12 127.0.0.1 7 8"), std::string(" -r 4 127.0.0.1 9")}) {
    EXPECT_NE(run_command(mbpoll + bad, &out), 0) << bad << ": " << out;
    EXPECT_NE(out.find("Illegal data address"), std::string::npos) << bad << ": " << out;
  }
  r = server.robot_registers();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->speed_mm_s, 1000);
  EXPECT_EQ(r->heartbeat, 42);
  ASSERT_EQ(run_command(mbpoll + " -r 1 -c 4 127.0.0.1", &out), 0) << out;
  EXPECT_NE(out.find("[1]: \t4"), std::string::npos) << "still FAULT: " << out;
}

// With reset_client_address, only that address may write the robot registers (a speed of 0
// written by anyone else would shrink S_p).
TEST(ModbusServer, RobotRegistersFromAnotherAddressAreRefused) {
  ModbusOptions o = loopback_modbus();
  o.reset_client_address = "127.0.0.2";
  ModbusServer server(o);
  std::string out;
  const std::string mbpoll = "mbpoll -m tcp -a 1 -t 4 -1 -o 2 -p " + std::to_string(server.port());
  EXPECT_NE(run_command(mbpoll + " -r 11 127.0.0.1 0 7", &out), 0) << out;
  EXPECT_NE(out.find("Illegal data address"), std::string::npos) << out;
  EXPECT_FALSE(server.robot_registers());
  EXPECT_EQ(server.stats().refused_robot_writes, 1u);
  // From 127.0.0.2 (libmodbus cannot choose its source address: a raw socket would; the attack
  // suite covers the coils that way), reads still work for anyone.
  ASSERT_EQ(run_command(mbpoll + " -r 11 -c 2 127.0.0.1", &out), 0) << out;
}

TEST(ModbusServer, ABusyPortIsAClearError) {
  ModbusServer first(loopback_modbus());
  ModbusOptions o;
  o.port = first.port();
  try {
    ModbusServer second(o);
    FAIL() << "bound twice";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(first.port())),
              std::string::npos)
        << e.what();
  }
}

std::string modbus_error(const ModbusOptions& o) {
  try {
    o.validate();
  } catch (const OptionError& e) {
    return e.what();
  }
  return "";
}

TEST(ModbusOptions, ANonLoopbackBindNeedsAllowRemoteAndWarns) {
  ModbusOptions o;
  EXPECT_EQ(modbus_error(o), "");
  EXPECT_EQ(modbus_remote_warning(o), "");
  o.bind_address = "127.0.0.2";  // all of 127.0.0.0/8 is loopback
  EXPECT_EQ(modbus_error(o), "");
  for (const char* remote : {"0.0.0.0", "192.168.1.20"}) {
    o.bind_address = remote;
    const std::string m = modbus_error(o);
    EXPECT_NE(m.find(std::string("outputs.modbus.bind_address = '") + remote + "'"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("allow_remote: true"), std::string::npos) << m;
    EXPECT_NE(m.find("write the reset coil"), std::string::npos) << m;
    o.allow_remote = true;
    EXPECT_EQ(modbus_error(o), "");
    const std::string w = modbus_remote_warning(o);
    EXPECT_NE(w.find(std::string("listens on ") + remote), std::string::npos) << w;
    EXPECT_NE(w.find("write the reset coil"), std::string::npos) << w;
    EXPECT_NE(w.find("any client may reset"), std::string::npos) << w;
    o.allow_remote = false;
  }
  // The server refuses it too (it validates its options).
  o.bind_address = "0.0.0.0";
  o.port = 0;
  EXPECT_THROW(ModbusServer server(o), OptionError);
}

TEST(ModbusOptions, RangesAreChecked) {
  auto with = [](auto set) {
    ModbusOptions o;
    set(o);
    return modbus_error(o);
  };
  EXPECT_NE(with([](ModbusOptions& o) { o.bind_address = "0127.0.0.1"; }), "");
  EXPECT_NE(with([](ModbusOptions& o) { o.bind_address = " 127.0.0.1"; }), "");
  EXPECT_EQ(with([](ModbusOptions& o) { o.unit_id = 255; }), "");
  EXPECT_NE(with([](ModbusOptions& o) { o.unit_id = 248; }).find("outputs.modbus.unit_id = 248"),
            std::string::npos);
  EXPECT_NE(with([](ModbusOptions& o) { o.max_clients = 0; }), "");
  EXPECT_NE(with([](ModbusOptions& o) {
              o.client_timeout_ms = 5;
            }).find("outputs.modbus.client_timeout_ms = 5"),
            std::string::npos);
  EXPECT_NE(with([](ModbusOptions& o) { o.idle_timeout_s = 0; }), "");
  EXPECT_NE(with([](ModbusOptions& o) { o.reset_max_press_ms = 50; }), "");
  EXPECT_NE(with([](ModbusOptions& o) {
              o.reset_client_address = "plc.local";
            }).find("outputs.modbus.reset_client_address = 'plc.local'"),
            std::string::npos);
  EXPECT_EQ(with([](ModbusOptions& o) { o.reset_client_address = "10.0.0.7"; }), "");
}

TEST(ModbusOptions, TheConfigKeysReachTheOptions) {
  const std::string cell =
      "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n"
      "outputs:\n  modbus: {bind_address: 0.0.0.0, allow_remote: true, port: 1600, unit_id: 7,\n"
      "           max_clients: 6, client_timeout_ms: 400, idle_timeout_s: 20,\n"
      "           reset_client_address: 10.0.0.7, reset_max_press_ms: 3000}\n";
  const MonitorConfig c = parse_monitor_config(cell, "cell.yml");
  ASSERT_TRUE(c.modbus);
  EXPECT_EQ(c.modbus->bind_address, "0.0.0.0");
  EXPECT_TRUE(c.modbus->allow_remote);
  EXPECT_EQ(c.modbus->port, 1600);
  EXPECT_EQ(c.modbus->unit_id, 7);
  EXPECT_EQ(c.modbus->max_clients, 6);
  EXPECT_EQ(c.modbus->client_timeout_ms, 400);
  EXPECT_EQ(c.modbus->idle_timeout_s, 20);
  EXPECT_EQ(c.modbus->reset_client_address, "10.0.0.7");
  EXPECT_EQ(c.modbus->reset_max_press_ms, 3000);
  try {
    parse_monitor_config(
        "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n"
        "outputs: {modbus: {bind_address: 0.0.0.0}}\n",
        "cell.yml");
    FAIL() << "a non-loopback bind without allow_remote was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("allow_remote: true"), std::string::npos) << e.what();
  }
}

MqttOptions mqtt_options(int port) {
  MqttOptions o;
  o.port = port;
  o.topic_prefix = "test/cell" + std::to_string(port);
  o.reconnect_min_s = 1;
  o.reconnect_max_s = 1;
  o.keepalive_s = 5;
  return o;
}

TEST(MqttPublisher, RetainedStateAndEventsReachASubscriber) {
  const int port = free_port();
  Broker broker(port);
  ASSERT_TRUE(broker.ready());
  MqttPublisher pub(mqtt_options(port));
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 10s));
  pub.publish_state("{\"state\": \"SLOW\"}");
  pub.publish_event("{\"event\": \"state\", \"to\": \"SLOW\"}");
  Subscriber first(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(first.wait_subscribed(30s));
  ASSERT_TRUE(first.wait_message("/state", "SLOW", 30s));
  // A subscriber that comes later still gets the retained state and the online flag.
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_subscribed(30s));
  Message m;
  ASSERT_TRUE(sub.wait_message("/state", "SLOW", 30s, &m));
  EXPECT_TRUE(m.retained);
  ASSERT_TRUE(sub.wait_message("/online", "true", 30s));
  pub.publish_event("{\"event\": \"state\", \"to\": \"STOP\"}");
  ASSERT_TRUE(sub.wait_message("/event", "STOP", 30s));
}

TEST(MqttPublisher, BrokerLossAndReturnReconnectsWhileModbusKeepsServing) {
  const int port = free_port();
  auto broker = std::make_unique<Broker>(port);
  ASSERT_TRUE(broker->ready());
  MqttPublisher pub(mqtt_options(port));
  ModbusServer modbus(loopback_modbus());
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 10s));
  pub.publish_state("{\"state\": \"CLEAR\"}");

  broker.reset();  // the broker goes away
  ASSERT_TRUE(wait_for([&] { return !pub.connected(); }, 10s));
  // The frame loop goes on: publishing neither blocks nor throws, events are counted as dropped.
  const auto t0 = std::chrono::steady_clock::now();
  pub.publish_state("{\"state\": \"STOP\"}");
  for (int i = 0; i < 100; ++i) pub.publish_event("{\"event\": \"x\"}");
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 100ms);
  EXPECT_GE(pub.dropped_events(), 100u);
  ModbusSnapshot s;
  s.state = SafetyState::kStop;
  modbus.update(s);
  std::string out;
  ASSERT_EQ(run_command("mbpoll -m tcp -a 1 -r 1 -c 1 -t 4 -1 -o 2 -p " +
                            std::to_string(modbus.port()) + " 127.0.0.1",
                        &out),
            0)
      << out;
  EXPECT_NE(out.find("[1]: \t3"), std::string::npos) << out;

  broker = std::make_unique<Broker>(port);  // it comes back (without the old retained message)
  ASSERT_TRUE(broker->ready());
  // Waits follow events, with limits far beyond what a loaded machine needs: the publisher is
  // connected (and has queued its state), the subscriber has its subscription acknowledged.
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s));
  EXPECT_GE(pub.connects(), 2u);
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_subscribed(30s));
  // The newest state must win on the broker: the CLEAR published just before the broker went
  // away may still be unacknowledged and is resent by libmosquitto on reconnection; the STOP
  // republished after it must be the last /state message (and what the broker retains).
  Message m;
  const bool newest = sub.wait_last("/state", "STOP", 30s, &m);
  if (!newest) sub.last_message("/state", &m);
  ASSERT_TRUE(newest) << "state republished on reconnect; last /state: " << m.payload;
  Subscriber late(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(late.wait_subscribed(30s));
  ASSERT_TRUE(late.wait_message("/state", "", 30s, &m));
  EXPECT_TRUE(m.retained);
  EXPECT_NE(m.payload.find("STOP"), std::string::npos) << "retained: " << m.payload;
}

TEST(MqttPublisher, NoBrokerAtStartIsRetried) {
  const int port = free_port();
  MqttPublisher pub(mqtt_options(port));
  pub.publish_state("{\"state\": \"FAULT\"}");
  EXPECT_FALSE(pub.connected());
  Broker broker(port);
  ASSERT_TRUE(broker.ready());
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 15s));
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_subscribed(30s));
  ASSERT_TRUE(sub.wait_message("/state", "FAULT", 30s));
}

// A TLS broker on 127.0.0.1 that requires a client certificate from the test CA and a user from
// the password file; the publisher's options to reach it with the right credentials.
struct SecureBroker {
  fs::path dir;
  TlsFiles tls;
  int port = free_port();
  std::unique_ptr<Broker> broker;
  explicit SecureBroker(const std::string& name) : dir(temp_dir(name)) {
    tls = make_tls_files(dir.string());
    if (!tls.ok) return;
    const std::string listener = "cafile " + tls.ca + "\ncertfile " + tls.server_cert +
                                 "\nkeyfile " + tls.server_key + "\nrequire_certificate true\n";
    broker = std::make_unique<Broker>(
        port, write_broker_config(dir.string(), "mosquitto.conf", port, listener, tls.passwd));
  }
  ~SecureBroker() {
    broker.reset();
    fs::remove_all(dir);
  }
  bool ready() const { return tls.ok && broker && broker->ready(); }
  MqttOptions good_options() const {
    MqttOptions o = mqtt_options(port);
    o.tls_ca_file = tls.ca;
    o.tls_cert_file = tls.client_cert;
    o.tls_key_file = tls.client_key;
    o.username = "headloc";
    const fs::path pw = dir / "monitor.password";
    std::ofstream(pw) << "s3cret\n";
    o.password_file = pw.string();
    return o;
  }
  SubscriberOptions subscriber() const {
    return {tls.ca, tls.client_cert, tls.client_key, "headloc", "s3cret"};
  }
};

TEST(MqttTls, RightCertificateAndPasswordDeliverTheRetainedState) {
  SecureBroker b("tls_good");
  ASSERT_TRUE(b.ready()) << b.tls.log;
  MqttPublisher pub(b.good_options());
  pub.publish_state("{\"state\": \"STOP\"}");
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s)) << pub.last_error();
  Subscriber sub(b.port, pub.options().topic_prefix + "/#", b.subscriber());
  ASSERT_TRUE(sub.wait_subscribed(30s));
  Message m;
  ASSERT_TRUE(sub.wait_message("/state", "STOP", 30s, &m));
  EXPECT_TRUE(m.retained);
  EXPECT_TRUE(sub.wait_message("/online", "true", 30s));
  EXPECT_EQ(pub.last_error(), "");
}

TEST(MqttTls, APasswordOnlyBrokerAcceptsTheRightUserAndRefusesAnonymous) {
  SecureBroker b("pw_only");  // for its password file; this broker is plain TCP
  ASSERT_TRUE(b.tls.ok) << b.tls.log;
  const int port = free_port();
  Broker broker(port, write_broker_config(b.dir.string(), "plain.conf", port, "", b.tls.passwd));
  ASSERT_TRUE(broker.ready());
  MqttOptions o = b.good_options();
  o.port = port;
  o.tls_ca_file = o.tls_cert_file = o.tls_key_file = "";
  MqttPublisher anonymous(mqtt_options(port));
  MqttPublisher pub(o);
  pub.publish_state("{\"state\": \"SLOW\"}");
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 30s)) << pub.last_error();
  SubscriberOptions so;
  so.username = "headloc";
  so.password = "s3cret";
  Subscriber sub(port, pub.options().topic_prefix + "/#", so);
  ASSERT_TRUE(sub.wait_subscribed(30s));
  ASSERT_TRUE(sub.wait_message("/state", "SLOW", 30s));
  ASSERT_TRUE(wait_for([&] { return anonymous.connect_failures() >= 1; }, 30s));
  EXPECT_FALSE(anonymous.connected());
  EXPECT_NE(anonymous.last_error().find("not authorised"), std::string::npos)
      << anonymous.last_error();
}

// Publishes the state `calls` times, 1 ms apart, while the broker refuses the publisher; the
// slowest call. The frame loop calls publish_state(): it must never wait for the network.
std::chrono::nanoseconds worst_publish_while_refused(MqttPublisher& pub, int calls) {
  std::chrono::nanoseconds worst{0};
  for (int i = 0; i < calls; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    pub.publish_state("{\"state\": \"STOP\", \"i\": " + std::to_string(i) + "}");
    worst = std::max(worst, std::chrono::steady_clock::now() - t0);
    std::this_thread::sleep_for(1ms);
  }
  return worst;
}

TEST(MqttTls, AWrongPasswordIsRefusedReportedAndNeverBlocksThePublisher) {
  SecureBroker b("tls_badpw");
  ASSERT_TRUE(b.ready()) << b.tls.log;
  MqttOptions o = b.good_options();
  o.password_file.clear();
  o.password = "wrong";
  MqttPublisher pub(o);
  const auto worst = worst_publish_while_refused(pub, 2000);  // at least 2 s of refusals
  ASSERT_TRUE(wait_for([&] { return pub.connect_failures() >= 2; }, 30s));
  EXPECT_FALSE(pub.connected());
  EXPECT_EQ(pub.connects(), 0u);
  EXPECT_NE(pub.last_error().find("not authorised"), std::string::npos) << pub.last_error();
  EXPECT_LT(worst, 20ms) << "worst publish_state() call while refused";
  std::printf("[ measured ] worst publish_state() while refused (wrong password): %.3f ms\n",
              std::chrono::duration<double, std::milli>(worst).count());
}

TEST(MqttTls, NoOrAnUntrustedClientCertificateIsRefusedAndReported) {
  SecureBroker b("tls_nocert");
  ASSERT_TRUE(b.ready()) << b.tls.log;
  for (const bool rogue : {false, true}) {
    MqttOptions o = b.good_options();
    o.tls_cert_file = rogue ? b.tls.rogue_cert : "";
    o.tls_key_file = rogue ? b.tls.rogue_key : "";
    MqttPublisher pub(o);
    const auto worst = worst_publish_while_refused(pub, 1000);
    ASSERT_TRUE(wait_for([&] { return pub.connect_failures() >= 2; }, 30s)) << rogue;
    EXPECT_FALSE(pub.connected());
    EXPECT_EQ(pub.connects(), 0u);
    EXPECT_NE(pub.last_error(), "") << rogue;
    EXPECT_LT(worst, 20ms) << "worst publish_state() call while refused";
    std::printf("[ measured ] worst publish_state() while refused (%s): %.3f ms; error: %s\n",
                rogue ? "untrusted certificate" : "no certificate",
                std::chrono::duration<double, std::milli>(worst).count(), pub.last_error().c_str());
  }
}

TEST(MqttTls, ABrokerCertificateFromAnotherCaIsRefused) {
  SecureBroker b("tls_badca");
  ASSERT_TRUE(b.ready()) << b.tls.log;
  MqttOptions o = b.good_options();
  o.tls_ca_file = b.tls.rogue_cert;  // trusts only the rogue self-signed certificate
  MqttPublisher pub(o);
  ASSERT_TRUE(wait_for([&] { return pub.connect_failures() >= 1; }, 30s));
  EXPECT_FALSE(pub.connected());
  EXPECT_NE(pub.last_error(), "");
}

TEST(MqttTls, MissingFilesAreStartUpErrorsNamingTheFile) {
  MqttOptions o = mqtt_options(1883);
  o.tls_ca_file = "/nonexistent/headloc-ca.crt";
  try {
    MqttPublisher pub(o);
    FAIL() << "started without its CA file";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/headloc-ca.crt"), std::string::npos)
        << e.what();
  }
  o = mqtt_options(1883);
  o.username = "headloc";
  o.password_file = "/nonexistent/headloc.password";
  EXPECT_THROW(MqttPublisher pub(o), FileError);
  o = mqtt_options(1883);
  o.tls_ca_file = "/etc/hostname";  // readable; a certificate without its key is refused
  o.tls_cert_file = "/etc/hostname";
  EXPECT_THROW(MqttPublisher pub(o), OptionError);
  o = mqtt_options(1883);
  o.password = "x";  // a password without a user name
  EXPECT_THROW(MqttPublisher pub(o), OptionError);
}

TEST(MqttTls, ConfigKeysResolveRelativeToTheConfigFileAndAMissingCaIsAnError) {
  const std::string base =
      "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n";
  const fs::path dir = temp_dir("tls_config");
  for (const char* f : {"ca.crt", "client.crt", "client.key", "mqtt.password"})
    std::ofstream(dir / f) << "x\n";
  const MonitorConfig c = parse_monitor_config(
      base +
          "outputs:\n  mqtt:\n    username: headloc\n    password_file: mqtt.password\n"
          "    tls: {ca_file: ca.crt, cert_file: client.crt, key_file: client.key}\n",
      dir / "cell.yml");
  ASSERT_TRUE(c.mqtt);
  EXPECT_EQ(c.mqtt->tls_ca_file, (dir / "ca.crt").string());
  EXPECT_EQ(c.mqtt->tls_cert_file, (dir / "client.crt").string());
  EXPECT_EQ(c.mqtt->tls_key_file, (dir / "client.key").string());
  EXPECT_EQ(c.mqtt->password_file, (dir / "mqtt.password").string());
  EXPECT_EQ(c.mqtt->resolved_password(), "x");
  try {
    const MonitorConfig bad = parse_monitor_config(
        base + "outputs: {mqtt: {tls: {ca_file: missing-ca.crt}}}\n", dir / "cell.yml");
    bad.validate();
    FAIL() << "a missing CA file was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "missing-ca.crt").string()), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(
      parse_monitor_config(base + "outputs: {mqtt: {tls: {cert_file: c.crt}}}\n", dir / "cell.yml"),
      FileError);  // ca_file is required in tls
  fs::remove_all(dir);
}

class Nobody : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override { return {}; }
  std::string describe() const override { return "nobody"; }
};

TEST(MqttPublisher, MetricsArePublishedOnRequest) {
  const int port = free_port();
  Broker broker(port);
  ASSERT_TRUE(broker.ready());
  MqttPublisher pub(mqtt_options(port));
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 10s));
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_message("/online", "true", 10s));
  Monitor monitor(one_zone_config(), test_rig(), std::nullopt);
  MonitorOutputs out;
  out.mqtt = &pub;
  std::atomic<bool> stop{false}, request{false};
  RunOptions ro;
  ro.stop = &stop;
  ro.metrics_request = &request;
  ro.metrics_period_s = 1e6;  // only the requested one
  bool requested = false;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame* f) {
    // Once the start's FAULT has lasted the hold time (1 s) and shows as STOP.
    if (f && step.state == SafetyState::kStop && !requested) request = requested = true;
  };
  NoiseSource source(NoiseSource::kEndless, 10ms);
  Nobody perception;
  std::thread run([&] { run_monitor(monitor, source, perception, out, ro); });
  Message m;
  const bool got = sub.wait_message("/metrics", "\"latency_ms\"", 10s, &m);
  stop = true;
  run.join();
  ASSERT_TRUE(got);
  EXPECT_FALSE(m.retained);
  EXPECT_NE(m.payload.find("\"frames\": "), std::string::npos) << m.payload;
  // The interlock holds the start's FAULT, shown as STOP once its faults cleared.
  EXPECT_NE(m.payload.find("\"state\": \"STOP\""), std::string::npos) << m.payload;
}

// Attention through the run loop to the PLC and the broker: a person in the slow zone facing away
// from the hazard (the zone rule on) reads back as Modbus register 7 = 1 (people in a slow or
// stop zone not facing the hazard), STOP (one level stricter than the slow zone) on register 0,
// and the MQTT state payload and an "attention" event say "away". Register 7 is 65535 with
// attention off.
class AwayPerson : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override {
    PerceptionResult r;
    // Straight ahead, 1.3 m behind the hazard (in the slow zone); yaw 180: the back to the camera;
    // the hazard lies between the camera and the person, so the face points away from it.
    r.heads.emplace_back(cv::Vec3d(0, 0.25, 3.3), cv::Rect(10, 10, 8, 8), 1.0,
                         PoseMeasurement{{180, 0, 0}, cv::Vec3d::all(0.95)});
    return r;
  }
  std::string describe() const override { return "a person facing away"; }
};

TEST(AttentionOutputs, ModbusRegisterAndMqttPayloadReadBack) {
  const int port = free_port();
  Broker broker(port);
  ASSERT_TRUE(broker.ready());
  MqttPublisher pub(mqtt_options(port));
  ASSERT_TRUE(wait_for([&] { return pub.connected(); }, 10s));
  Subscriber sub(port, pub.options().topic_prefix + "/#");
  ASSERT_TRUE(sub.wait_subscribed(30s));
  ModbusServer server(loopback_modbus());
  MonitorConfig c = one_zone_config();  // hazard (0, 0, 2), floor 1.5 m below, stop zone 1 m
  c.zones.push_back({"near", ZoneKind::kSlow, 1.5});
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  AttentionOptions a;
  a.pose_model = "pose.yml.gz";  // the perception here brings its own poses
  a.stricter_within_m = 1.5;
  c.attention = a;
  Monitor monitor(c, test_rig(), std::nullopt);
  MonitorOutputs out;
  out.mqtt = &pub;
  out.modbus = &server;
  std::atomic<bool> stop{false};
  RunOptions ro;
  ro.stop = &stop;
  NoiseSource source(NoiseSource::kEndless, 10ms);
  AwayPerson perception;
  std::thread run([&] { run_monitor(monitor, source, perception, out, ro); });
  Message state, event;
  const bool got_state = sub.wait_message("/state", "\"attention\": \"away\"", 20s, &state);
  const bool got_event = sub.wait_message("/event", "\"event\": \"attention\"", 20s, &event);
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_NE(ctx, nullptr);
  modbus_set_slave(ctx, 1);
  ASSERT_EQ(modbus_connect(ctx), 0);
  std::uint16_t regs[8] = {};
  const bool stopped = wait_for(
      [&] {
        return modbus_read_registers(ctx, 0, 8, regs) == 8 && regs[modbus_map::kState] == 3 &&
               regs[modbus_map::kNotFacingInSlowStop] == 1;
      },
      20s);
  modbus_close(ctx);
  modbus_free(ctx);
  stop = true;
  run.join();
  ASSERT_TRUE(got_state);
  EXPECT_NE(state.payload.find("\"not_facing_in_slow_stop\": 1"), std::string::npos)
      << state.payload;
  ASSERT_TRUE(got_event);
  EXPECT_NE(event.payload.find("\"to\": \"away\""), std::string::npos) << event.payload;
  EXPECT_TRUE(stopped) << "state " << regs[0] << ", register 7 " << regs[7];
  EXPECT_EQ(regs[modbus_map::kPeople], 1);
}

TEST(AttentionOutputs, RegisterSevenIsUnsetWithAttentionOff) {
  ModbusServer server(loopback_modbus());
  ModbusSnapshot s;
  s.state = SafetyState::kSlow;
  server.update(s);
  modbus_t* ctx = modbus_new_tcp("127.0.0.1", server.port());
  ASSERT_NE(ctx, nullptr);
  modbus_set_slave(ctx, 1);
  ASSERT_EQ(modbus_connect(ctx), 0);
  std::uint16_t reg = 0;
  ASSERT_EQ(modbus_read_registers(ctx, modbus_map::kNotFacingInSlowStop, 1, &reg), 1);
  EXPECT_EQ(reg, modbus_map::kNobody);
  s.not_facing_in_slow_stop = 2;
  server.update(s);
  ASSERT_EQ(modbus_read_registers(ctx, modbus_map::kNotFacingInSlowStop, 1, &reg), 1);
  EXPECT_EQ(reg, 2);
  modbus_close(ctx);
  modbus_free(ctx);
}

}  // namespace
}  // namespace headloc
