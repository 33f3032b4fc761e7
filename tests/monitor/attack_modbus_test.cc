// The attack suite, Modbus TCP (docs/safety.md, "What the attack suite covers"): clients that stop
// reading, sit idle, drip a byte at a time or flood; a held reset coil, wrong unit ids and a reset
// from a client address that is not the configured one. Everything on 127.0.0.1 (and 127.0.0.2 as
// a second loopback address), every loop bounded in count and time, every attacker stopping itself.
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <thread>
#include <vector>

#include "../common/temp_dir.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/modbus_server.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"
#include "test_servers.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;
using testing_servers::wait_for;
using Clock = std::chrono::steady_clock;
using Bytes = std::vector<std::uint8_t>;

ModbusOptions loopback_modbus() {
  ModbusOptions o;
  o.port = 0;  // any free port
  return o;
}

// update() copies a few registers under a mutex that no socket call holds: microseconds. The
// bound is generous for a loaded 2-core machine and far below what any wait for a client costs.
constexpr double kMaxUpdateMs = 50;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// A TCP connection to 127.0.0.1:port from `source` (any loopback address), with a receive buffer
// of rcvbuf bytes if > 0 (set before connecting, so that the window is small from the start).
// Returns -1 if it cannot connect.
int connect_raw(int port, const char* source = "127.0.0.1", int rcvbuf = 0) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  if (rcvbuf > 0) setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  sockaddr_in from{};
  from.sin_family = AF_INET;
  inet_pton(AF_INET, source, &from.sin_addr);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  to.sin_port = htons(static_cast<std::uint16_t>(port));
  if (bind(fd, reinterpret_cast<sockaddr*>(&from), sizeof(from)) != 0 ||
      connect(fd, reinterpret_cast<sockaddr*>(&to), sizeof(to)) != 0) {
    close(fd);
    return -1;
  }
  const int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  return fd;
}

// One Modbus TCP frame: MBAP header (transaction, protocol 0, length, unit) and the PDU.
Bytes frame(std::uint16_t transaction, std::uint8_t unit, const Bytes& pdu) {
  const auto length = static_cast<std::uint16_t>(pdu.size() + 1);
  Bytes f(7 + pdu.size());
  f[0] = static_cast<std::uint8_t>(transaction >> 8);
  f[1] = static_cast<std::uint8_t>(transaction);
  f[4] = static_cast<std::uint8_t>(length >> 8);
  f[5] = static_cast<std::uint8_t>(length);
  f[6] = unit;
  std::copy(pdu.begin(), pdu.end(), f.begin() + 7);
  return f;
}

// PDU of a request with function code and two 16-bit fields (address, count or value).
Bytes pdu(std::uint8_t function, std::uint16_t a, std::uint16_t b) {
  return {function, static_cast<std::uint8_t>(a >> 8), static_cast<std::uint8_t>(a),
          static_cast<std::uint8_t>(b >> 8), static_cast<std::uint8_t>(b)};
}

Bytes write_coil(std::uint16_t transaction, std::uint8_t unit, bool on) {
  return frame(transaction, unit, pdu(5, modbus_map::kCoilReset, on ? 0xff00 : 0x0000));
}

bool send_all(int fd, const Bytes& bytes) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = send(fd, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

// Reads exactly n bytes within timeout; false on timeout, error or close.
bool read_exact(int fd, std::uint8_t* out, std::size_t n, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  std::size_t got = 0;
  while (got < n) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now());
    if (left.count() <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) return false;
    const ssize_t r = recv(fd, out + got, n - got, 0);
    if (r <= 0) return false;
    got += static_cast<std::size_t>(r);
  }
  return true;
}

// Sends a request and reads one reply frame; nullopt if none comes within timeout or the server
// closed the connection.
std::optional<Bytes> transact(int fd, const Bytes& request,
                              std::chrono::milliseconds timeout = 2000ms) {
  if (!send_all(fd, request)) return std::nullopt;
  Bytes header(7);
  if (!read_exact(fd, header.data(), 7, timeout)) return std::nullopt;
  const int length = (header[4] << 8) | header[5];
  if (length < 2) return std::nullopt;
  Bytes reply(static_cast<std::size_t>(6 + length));
  std::copy(header.begin(), header.end(), reply.begin());
  if (!read_exact(fd, reply.data() + 7, reply.size() - 7, timeout)) return std::nullopt;
  return reply;
}

// True when the peer closed the connection (or reset it) within timeout.
bool closed_by_server(int fd, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  std::uint8_t sink[256];
  while (Clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 50) > 0) {
      const ssize_t r = recv(fd, sink, sizeof(sink), 0);
      if (r <= 0) return true;
    }
  }
  return false;
}

// Stops and joins an attacker thread however the test ends (a failed ASSERT returns early).
struct Joiner {
  std::thread& thread;
  std::atomic<bool>& done;
  void join() {
    done = true;
    if (thread.joinable()) thread.join();
  }
  ~Joiner() { join(); }
};

// A PLC: a libmodbus client with a response timeout.
struct Plc {
  modbus_t* ctx = nullptr;
  Plc(int port, int unit = 1, std::chrono::milliseconds timeout = 1000ms) {
    ctx = modbus_new_tcp("127.0.0.1", port);
    modbus_set_slave(ctx, unit);
    const auto ms = timeout.count();
    modbus_set_response_timeout(ctx, static_cast<std::uint32_t>(ms / 1000),
                                static_cast<std::uint32_t>(ms % 1000) * 1000);
  }
  ~Plc() {
    modbus_close(ctx);
    modbus_free(ctx);
  }
  bool connect() { return modbus_connect(ctx) == 0; }
  std::optional<int> state() {
    std::uint16_t reg = 0;
    if (modbus_read_registers(ctx, modbus_map::kState, 1, &reg) != 1) return std::nullopt;
    return reg;
  }
  bool write_reset(bool on) { return modbus_write_bit(ctx, modbus_map::kCoilReset, on) == 1; }
};

// An attacker that connects with a tiny receive buffer, floods read requests (512 per send()) and
// never reads a reply; when the server drops it, it connects again. It stops itself after
// `lifetime` (or when done is set). `blocked`: its send would have blocked (the server stopped
// reading it); `drops`: the server dropped it.
class NeverReadingClient {
 public:
  NeverReadingClient(int port, std::chrono::milliseconds lifetime)
      : thread_([this, port, lifetime] { run(port, lifetime); }) {}
  ~NeverReadingClient() { stop(); }
  void stop() {
    done_ = true;
    if (thread_.joinable()) thread_.join();
  }
  bool established() const { return blocked_ || drops_ > 0; }
  int drops() const { return drops_; }

 private:
  void run(int port, std::chrono::milliseconds lifetime) {
    const Bytes one = frame(1, 1, pdu(3, 0, modbus_map::kRegisters));
    Bytes batch;
    for (int i = 0; i < 512; ++i) batch.insert(batch.end(), one.begin(), one.end());
    const auto end = Clock::now() + lifetime;
    while (!done_ && Clock::now() < end) {
      const int fd = connect_raw(port, "127.0.0.1", 256);
      if (fd < 0) break;
      std::size_t pos = 0;
      while (!done_ && Clock::now() < end) {
        const ssize_t n =
            send(fd, batch.data() + pos, batch.size() - pos, MSG_NOSIGNAL | MSG_DONTWAIT);
        if (n > 0) {
          pos = (pos + static_cast<std::size_t>(n)) % batch.size();
        } else if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
          blocked_ = true;
          std::this_thread::sleep_for(1ms);
        } else {
          ++drops_;
          break;
        }
      }
      close(fd);
    }
  }
  std::atomic<bool> done_{false}, blocked_{false};
  std::atomic<int> drops_{0};
  std::thread thread_;  // last: starts after the flags exist
};

// A client that floods read requests and never reads a reply, with a tiny receive buffer, must
// not stall update() (the frame loop) or force_fault() (the watchdog). Before the fix the server
// thread blocked in send() holding the register mutex, so update() waited until the attacker gave
// up (worst 2.3 to 3.1 s here, with an attacker that gives up after 4 s).
TEST(AttackModbus, AClientThatNeverReadsCannotStallTheFrameLoop) {
  ModbusServer server(loopback_modbus());
  NeverReadingClient attacker(server.port(), 4s);
  ASSERT_TRUE(wait_for([&] { return attacker.established(); }, 10s));
  ModbusSnapshot s;
  s.state = SafetyState::kClear;
  std::vector<double> all;
  for (int i = 0; i < 200; ++i) {  // 2 s of frames at 100 Hz, under attack
    const auto t0 = Clock::now();
    if (i % 50 == 49)
      server.force_fault(static_cast<std::uint32_t>(FaultCode::kWatchdog));
    else
      server.update(s);
    all.push_back(ms_since(t0));
    std::this_thread::sleep_for(10ms);
  }
  attacker.stop();
  std::sort(all.begin(), all.end());
  std::printf(
      "[ measured ] update()/force_fault() under a never-reading client: median %.3f ms, "
      "worst %.3f ms over %zu calls; attacker dropped %d times\n",
      all[all.size() / 2], all.back(), all.size(), attacker.drops());
  EXPECT_LT(all.back(), kMaxUpdateMs) << "update() waited for a client";
  EXPECT_GE(attacker.drops(), 1) << "the client that stopped reading was never dropped";
  EXPECT_GE(server.stats().dropped_stuck, 1u);
  // A PLC still reads, and sees every update.
  Plc plc(server.port());
  ASSERT_TRUE(plc.connect());
  std::uint16_t regs[4] = {};
  ASSERT_EQ(modbus_read_registers(plc.ctx, 0, 4, regs), 4);
  EXPECT_EQ(regs[modbus_map::kHeartbeat], 196);  // 4 of the 200 calls were force_fault
}

class EmptyCell : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame&, const SearchPlan&) override { return {}; }
  std::string describe() const override { return "empty cell"; }
};

// The whole run loop with a never-reading client on its Modbus server: every frame is processed
// and logged in the status log, no gap between steps comes near the watchdog, and the watchdog
// never trips. The cell is empty, so any state is at least as strict as the truth; the PLC sees
// the heartbeat of every step.
TEST(AttackModbus, TheRunLoopKeepsFlowingUnderANeverReadingClient) {
  MonitorConfig config = testing_cell::one_zone_config();
  config.faults.watchdog_ms = 500;
  Monitor monitor(config, testing_cell::test_rig(), std::nullopt);
  testing_sources::NoiseSource source(150, 10ms, ReadStatus::kEnd);
  EmptyCell perception;
  ModbusServer modbus(loopback_modbus());
  const std::filesystem::path status_file =
      test::process_temp_dir("headloc_attack_modbus") / "status.jsonl";
  JsonLinesFile status(status_file, true);
  MonitorOutputs out;
  out.modbus = &modbus;
  out.status_log = &status;
  NeverReadingClient attacker(modbus.port(), 6s);
  ASSERT_TRUE(wait_for([&] { return attacker.established(); }, 10s));
  RunOptions ro;
  ro.lossless = true;
  double worst_gap_ms = 0;
  std::optional<Clock::time_point> last;
  ro.on_step = [&](const MonitorStep&, const StereoFrame*) {
    const auto now = Clock::now();
    if (last)
      worst_gap_ms =
          std::max(worst_gap_ms, std::chrono::duration<double, std::milli>(now - *last).count());
    last = now;
  };
  const RunSummary summary = run_monitor(monitor, source, perception, out, ro);
  attacker.stop();
  std::printf(
      "[ measured ] run loop under a never-reading Modbus client: %llu frames, worst gap "
      "between steps %.1f ms, watchdog trips %llu, attacker dropped %d times\n",
      static_cast<unsigned long long>(summary.frames), worst_gap_ms,
      static_cast<unsigned long long>(summary.watchdog_trips), attacker.drops());
  EXPECT_EQ(summary.frames, 150u);
  EXPECT_EQ(status.lines(), summary.frames) << "the status log kept flowing";
  EXPECT_EQ(summary.watchdog_trips, 0u);
  EXPECT_LT(worst_gap_ms, 250.0) << "a step waited for the Modbus client";
  Plc plc(modbus.port());
  ASSERT_TRUE(plc.connect());
  std::uint16_t heartbeat = 0;
  ASSERT_EQ(modbus_read_registers(plc.ctx, modbus_map::kHeartbeat, 1, &heartbeat), 1);
  EXPECT_EQ(heartbeat, summary.frames + summary.timeouts);
  std::filesystem::remove(status_file);
}

// More idle connections than max_clients must not lock the PLC out: a new connection drops the
// oldest idle one. Before the fix the fifth connection was refused, so the PLC could not connect.
TEST(AttackModbus, IdleConnectionsDoNotLockThePlcOut) {
  ModbusOptions o = loopback_modbus();
  o.max_clients = 4;
  ModbusServer server(o);
  std::vector<int> idle;
  for (int i = 0; i < 6; ++i) idle.push_back(connect_raw(server.port()));
  Plc plc(server.port());
  ASSERT_TRUE(plc.connect());
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(plc.state()) << "poll " << i;
  // More idle connections after the PLC: they displace each other, not the PLC that polls.
  for (int i = 0; i < 6; ++i) idle.push_back(connect_raw(server.port()));
  for (int i = 0; i < 5; ++i) EXPECT_TRUE(plc.state()) << "poll " << i << " after more idlers";
  const ModbusStats st = server.stats();
  EXPECT_EQ(st.accepted, 13u);
  EXPECT_EQ(st.dropped_for_new, 9u);
  EXPECT_LE(st.clients, 4);
  for (int fd : idle) close(fd);
}

// A client that sends a request one byte every 0.45 s must not delay the PLC: before the fix the
// server thread sat in modbus_receive on the half frame and 9 of 19 PLC polls timed out.
TEST(AttackModbus, ADrippingClientDoesNotDelayThePlc) {
  ModbusServer server(loopback_modbus());
  std::atomic<bool> done{false};
  std::atomic<int> dripped{0};
  std::thread dripper([&] {
    const Bytes request = frame(7, 1, pdu(3, 0, 4));
    const auto end = Clock::now() + 20s;
    while (!done && Clock::now() < end) {
      const int fd = connect_raw(server.port());
      if (fd < 0) break;
      bool alive = true;
      for (int i = 0; alive && !done && Clock::now() < end && i < 1000; ++i) {
        alive = send(fd, &request[i % request.size()], 1, MSG_NOSIGNAL) == 1;
        if (alive) ++dripped;
        for (int k = 0; k < 45 && !done; ++k) std::this_thread::sleep_for(10ms);
      }
      close(fd);  // dropped by the server (or done): drip again on a new connection
    }
  });
  Joiner join_dripper{dripper, done};
  ASSERT_TRUE(wait_for([&] { return dripped >= 2; }, 10s));
  Plc plc(server.port(), 1, 1000ms);
  ASSERT_TRUE(plc.connect());
  int ok = 0;
  double worst_ms = 0;
  for (int i = 0; i < 20; ++i) {
    const auto t0 = Clock::now();
    const bool read = plc.state().has_value();
    worst_ms = std::max(worst_ms, ms_since(t0));
    if (read) ++ok;
    std::this_thread::sleep_for(100ms);
  }
  join_dripper.join();
  std::printf("[ measured ] PLC polls with a dripping client: %d of 20 answered, worst %.1f ms\n",
              ok, worst_ms);
  EXPECT_EQ(ok, 20);
  EXPECT_GE(server.stats().dropped_slow, 1u) << "the dripping client was never dropped";
}

// A reset coil held at 1 (written 1 every 100 ms for 2 s) must never request a reset: before the
// fix every write of 1 was a reset, so a held button restarted the robot by itself.
TEST(AttackModbus, AHeldResetCoilNeverRequestsAReset) {
  ModbusServer server(loopback_modbus());
  Plc plc(server.port());
  ASSERT_TRUE(plc.connect());
  int resets = 0;
  for (int i = 0; i < 20; ++i) {
    ASSERT_TRUE(plc.write_reset(true)) << "write " << i;
    if (server.take_reset_request()) ++resets;
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_EQ(resets, 0);
}

// A press held longer than reset_max_press_ms (a stuck button, a PLC that latched the bit) is
// void: its release resets nothing. A press whose connection is dropped resets nothing either.
TEST(AttackModbus, AStuckPressAndAnAbandonedPressResetNothing) {
  ModbusOptions o = loopback_modbus();
  o.reset_max_press_ms = 300;
  ModbusServer server(o);
  {
    Plc plc(server.port());
    ASSERT_TRUE(plc.connect());
    const auto pressed = Clock::now();
    ASSERT_TRUE(plc.write_reset(true));
    while (ms_since(pressed) < 500) {  // held past the limit, rewritten every 100 ms
      ASSERT_TRUE(plc.write_reset(true));
      std::this_thread::sleep_for(100ms);
    }
    ASSERT_TRUE(plc.write_reset(false));
    EXPECT_FALSE(server.take_reset_request()) << "released after a press too long";
    EXPECT_EQ(server.stats().void_presses, 1u);
    ASSERT_TRUE(plc.write_reset(true));  // pressed, then the PLC goes away
  }
  Plc other(server.port());
  ASSERT_TRUE(other.connect());
  // The press of the closed connection was cancelled when it was dropped: the coil reads 0 and
  // this release is no reset (wait for the drop to be seen: the server notices the close).
  ASSERT_TRUE(wait_for(
      [&] {
        std::uint8_t coil = 1;
        return modbus_read_bits(other.ctx, modbus_map::kCoilReset, 1, &coil) == 1 && coil == 0;
      },
      5s));
  ASSERT_TRUE(other.write_reset(false));
  EXPECT_FALSE(server.take_reset_request());
}

// A press (0 -> 1) and a release (1 -> 0) is exactly one reset request, on the release, and it
// names the client (the run loop logs it).
TEST(AttackModbus, PressAndReleaseIsExactlyOneReset) {
  ModbusServer server(loopback_modbus());
  Plc plc(server.port());
  ASSERT_TRUE(plc.connect());
  std::vector<bool> seen;
  for (const bool coil : {false, true, true, true, false, false, true, false}) {
    ASSERT_TRUE(plc.write_reset(coil));
    const std::optional<ResetRequest> r = server.take_reset_request();
    if (r) {
      EXPECT_EQ(r->client_address, "127.0.0.1");
      EXPECT_GT(r->client_port, 0);
      EXPECT_GE(r->press_ms, 0.0);
    }
    seen.push_back(r.has_value());
  }
  EXPECT_EQ(seen, (std::vector<bool>{false, false, false, false, true, false, false, true}));
  EXPECT_EQ(server.stats().resets, 2u);
}

// Only the configured unit id is answered: a request for another id (2, the broadcast id 0, the
// TCP "no gateway" id 255) gets exception 0x0B (gateway target failed to respond): it cannot
// write the reset coil nor read the state. Before the fix every unit id was served.
TEST(AttackModbus, AWrongUnitIdCannotWriteTheReset) {
  ModbusServer server(loopback_modbus());
  const int fd = connect_raw(server.port());
  ASSERT_GE(fd, 0);
  std::uint16_t t = 1;
  for (const std::uint8_t unit : {2, 0, 255}) {
    for (const bool on : {true, false}) {
      const auto reply = transact(fd, write_coil(t++, unit, on));
      ASSERT_TRUE(reply) << "unit " << int(unit);
      EXPECT_EQ(reply->at(7), 0x85) << "unit " << int(unit);
      EXPECT_EQ(reply->at(8), 0x0b) << "unit " << int(unit);
    }
    EXPECT_FALSE(server.take_reset_request()) << "unit " << int(unit);
    const auto read = transact(fd, frame(t++, unit, pdu(3, 0, 1)));
    ASSERT_TRUE(read);
    EXPECT_EQ(read->at(7), 0x83) << "unit " << int(unit);
    EXPECT_EQ(read->at(8), 0x0b) << "unit " << int(unit);
  }
  close(fd);
  // A libmodbus PLC set to the wrong unit id sees a clear error at once, not a timeout.
  Plc wrong(server.port(), 2);
  ASSERT_TRUE(wrong.connect());
  EXPECT_FALSE(wrong.write_reset(true));
  EXPECT_EQ(errno, EMBXGTAR);
  EXPECT_FALSE(wrong.write_reset(false));
  EXPECT_FALSE(server.take_reset_request());
  EXPECT_EQ(server.stats().wrong_unit, 11u);
}

// With reset_client_address set, a reset from another client address (127.0.0.2, a second
// loopback address) is refused with exception 2 while its reads still work; the configured
// address resets, and the request names it. Before the fix any client could reset.
TEST(AttackModbus, AResetFromAnotherAddressIsRefused) {
  ModbusOptions o = loopback_modbus();
  o.reset_client_address = "127.0.0.1";
  ModbusServer server(o);
  const int other = connect_raw(server.port(), "127.0.0.2");
  ASSERT_GE(other, 0) << "cannot bind 127.0.0.2";
  std::uint16_t t = 1;
  for (const bool on : {true, false}) {
    const auto reply = transact(other, write_coil(t++, 1, on));
    ASSERT_TRUE(reply);
    EXPECT_EQ(reply->at(7), 0x85);
    EXPECT_EQ(reply->at(8), 0x02);
  }
  EXPECT_FALSE(server.take_reset_request());
  EXPECT_EQ(server.stats().refused_resets, 2u);
  const auto read = transact(other, frame(t++, 1, pdu(3, modbus_map::kState, 1)));
  ASSERT_TRUE(read);
  EXPECT_EQ(read->at(7), 3);
  close(other);
  const int plc = connect_raw(server.port(), "127.0.0.1");
  ASSERT_GE(plc, 0);
  for (const bool on : {true, false}) {
    const auto reply = transact(plc, write_coil(t++, 1, on));
    ASSERT_TRUE(reply);
    EXPECT_EQ(reply->at(7), 5);
  }
  const std::optional<ResetRequest> r = server.take_reset_request();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->client_address, "127.0.0.1");
  close(plc);
}

// The robot registers (10 speed, 11 heartbeat: dynamic separation) under the same rule: with
// reset_client_address set, a write from any other address gets exception 2 and changes nothing
// (a speed of 0 written by an intruder would shrink S_p); the configured address writes.
TEST(AttackModbus, RobotSpeedFromAnotherAddressIsRefused) {
  ModbusOptions o = loopback_modbus();
  o.reset_client_address = "127.0.0.2";
  ModbusServer server(o);
  const Bytes both = {16, 0, modbus_map::kRobotSpeedMmS, 0, 2, 4, 0, 0, 0, 9};  // 0 mm/s, hb 9
  const int other = connect_raw(server.port(), "127.0.0.1");
  ASSERT_GE(other, 0);
  std::uint16_t t = 1;
  for (const Bytes& p : {both, pdu(6, modbus_map::kRobotHeartbeat, 10)}) {
    const auto reply = transact(other, frame(t++, 1, p));
    ASSERT_TRUE(reply);
    EXPECT_EQ(reply->at(7), p[0] | 0x80);
    EXPECT_EQ(reply->at(8), 0x02);
  }
  close(other);
  EXPECT_FALSE(server.robot_registers());
  EXPECT_EQ(server.stats().refused_robot_writes, 2u);
  const int plc = connect_raw(server.port(), "127.0.0.2");
  ASSERT_GE(plc, 0) << "cannot bind 127.0.0.2";
  const auto reply = transact(plc, frame(t++, 1, both));
  ASSERT_TRUE(reply);
  EXPECT_EQ(reply->at(7), 16);
  EXPECT_EQ(reply->size(), 12u);  // function, address, quantity
  const std::optional<RobotRegisters> r = server.robot_registers();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->speed_mm_s, 0);
  EXPECT_EQ(r->heartbeat, 9);
  close(plc);
}

// Malformed and unsupported requests: exception 1 for a function other than 1, 3, 5, 6, 16 (the
// write function 15 included), 2 for an address outside the map, a write to any coil but 8 and 9
// or to any register but 10 and 11, 3 for a bad quantity, byte count, coil value or PDU length; a
// frame that is not Modbus TCP (protocol id, length) drops the connection. Nothing of it changes
// a register.
TEST(AttackModbus, MalformedAndUnsupportedRequestsGetExceptionsOrTheDrop) {
  ModbusServer server(loopback_modbus());
  ModbusSnapshot s;
  s.state = SafetyState::kStop;
  server.update(s);
  const int fd = connect_raw(server.port());
  ASSERT_GE(fd, 0);
  struct Case {
    Bytes pdu;
    std::uint8_t exception;
  };
  const std::vector<Case> cases = {
      {pdu(2, 0, 1), 0x01},                                // read discrete inputs
      {pdu(4, 0, 1), 0x01},                                // read input registers
      {pdu(6, modbus_map::kState, 0), 0x02},               // write a register the monitor owns
      {pdu(6, modbus_map::kRobotHeartbeat + 1, 0), 0x02},  // past the robot registers
      {pdu(6, modbus_map::kRobotSpeedMmS - 1, 0), 0x02},   // before them
      {{16, 0, 0, 0, 1, 2, 0, 0}, 0x02},                   // write registers at 0
      {{16, 0, 11, 0, 2, 4, 0, 1, 0, 2}, 0x02},            // 11 and 12: past the robot registers
      {{16, 0, 9, 0, 2, 4, 0, 1, 0, 2}, 0x02},             // 9 and 10
      {{16, 0, 10, 0, 0, 0}, 0x03},                        // quantity 0
      {{16, 0, 10, 0, 124, 248}, 0x03},                    // quantity above 123
      {{16, 0, 10, 0, 2, 2, 0, 1, 0, 2}, 0x03},            // byte count not 2 x quantity
      {{16, 0, 10, 0, 2, 4, 0, 1, 0}, 0x03},               // values cut short
      {{16, 0, 10, 0, 1, 2, 0, 1, 0}, 0x03},               // a byte too many
      {{16, 0, 10, 0, 1}, 0x03},                           // no byte count
      {{6, 0, 10, 0}, 0x03},                               // write register, PDU too short
      {{6, 0, 10, 0, 1, 0}, 0x03},                         // PDU too long
      {{15, 0, 8, 0, 1, 1, 1}, 0x01},                      // write coils
      {{43, 14, 1, 0}, 0x01},                              // device identification
      {pdu(3, 0, modbus_map::kRegisters + 1), 0x02},       // past the registers
      {pdu(3, modbus_map::kRegisters, 1), 0x02},           //
      {pdu(1, 0, modbus_map::kCoils + 1), 0x02},           // past the coils
      {pdu(5, modbus_map::kCoilStop, 0x0000), 0x02},       // a coil that is not the reset
      {pdu(3, 0, 0), 0x03},                                // quantity 0
      {pdu(3, 0, 126), 0x03},                              // quantity above 125
      {pdu(5, modbus_map::kCoilReset, 0x1234), 0x03},      // coil value neither 0 nor FF00
      {{3, 0, 0}, 0x03},                                   // PDU too short
      {{3, 0, 0, 0, 1, 9}, 0x03},                          // PDU too long
  };
  std::uint16_t t = 1;
  for (const Case& c : cases) {
    const auto reply = transact(fd, frame(t, 1, c.pdu));
    ASSERT_TRUE(reply) << "function " << int(c.pdu[0]);
    EXPECT_EQ(reply->at(0), t >> 8);
    EXPECT_EQ(reply->at(1), t & 0xff) << "the transaction id is echoed";
    EXPECT_EQ(reply->at(7), c.pdu[0] | 0x80) << "function " << int(c.pdu[0]);
    EXPECT_EQ(reply->at(8), c.exception) << "function " << int(c.pdu[0]) << " case " << t;
    ++t;
  }
  const auto state = transact(fd, frame(t++, 1, pdu(3, modbus_map::kState, 1)));
  ASSERT_TRUE(state);
  EXPECT_EQ(state->at(10), 3) << "still STOP";
  EXPECT_FALSE(server.robot_registers()) << "a refused write wrote a robot register";
  EXPECT_EQ(server.stats().robot_writes, 0u);
  close(fd);
  // Not Modbus TCP: protocol id 1, length 0, length 300.
  for (const Bytes& bad :
       {Bytes{0, 1, 0, 1, 0, 6, 1, 3, 0, 0, 0, 1}, Bytes{0, 1, 0, 0, 0, 0, 1, 3, 0, 0, 0, 1},
        Bytes{0, 1, 0, 0, 0x01, 0x2c, 1, 3, 0, 0, 0, 1}}) {
    const int b = connect_raw(server.port());
    ASSERT_GE(b, 0);
    ASSERT_TRUE(send_all(b, bad));
    EXPECT_TRUE(closed_by_server(b, 5s));
    close(b);
  }
  EXPECT_EQ(server.stats().dropped_bad_frame, 3u);
}

// A client that floods requests as fast as it can (64 in flight, reading the replies) must not
// starve the PLC: every poll is answered.
TEST(AttackModbus, AFloodingClientDoesNotStarveThePlc) {
  ModbusServer server(loopback_modbus());
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> flooded{0};
  std::thread flooder([&] {
    const int fd = connect_raw(server.port());
    if (fd < 0) return;
    const Bytes one = frame(9, 1, pdu(3, 0, modbus_map::kRegisters));
    Bytes batch;
    for (int i = 0; i < 64; ++i) batch.insert(batch.end(), one.begin(), one.end());
    std::vector<std::uint8_t> replies(64 * (9 + 2 * modbus_map::kRegisters));
    const auto end = Clock::now() + 10s;
    while (!done && Clock::now() < end) {
      if (!send_all(fd, batch) || !read_exact(fd, replies.data(), replies.size(), 2000ms)) break;
      flooded += 64;
    }
    close(fd);
  });
  Joiner join_flooder{flooder, done};
  ASSERT_TRUE(wait_for([&] { return flooded >= 640; }, 10s));
  Plc plc(server.port(), 1, 1000ms);
  ASSERT_TRUE(plc.connect());
  int ok = 0;
  double worst_ms = 0;
  for (int i = 0; i < 20; ++i) {
    const auto t0 = Clock::now();
    if (plc.state()) ++ok;
    worst_ms = std::max(worst_ms, ms_since(t0));
    std::this_thread::sleep_for(20ms);
  }
  join_flooder.join();
  std::printf(
      "[ measured ] PLC polls with a flooding client (%llu requests): %d of 20 answered, "
      "worst %.1f ms\n",
      static_cast<unsigned long long>(flooded.load()), ok, worst_ms);
  EXPECT_EQ(ok, 20);
  EXPECT_EQ(server.stats().dropped_stuck, 0u) << "a client that reads its replies was dropped";
}

// A connection that sends nothing is dropped after idle_timeout_s, so that forgotten or hostile
// connections do not keep their slot.
TEST(AttackModbus, AnIdleClientIsDroppedAfterTheIdleTimeout) {
  ModbusOptions o = loopback_modbus();
  o.idle_timeout_s = 1;
  ModbusServer server(o);
  const int fd = connect_raw(server.port());
  ASSERT_GE(fd, 0);
  const auto t0 = Clock::now();
  EXPECT_TRUE(closed_by_server(fd, 10s));
  EXPECT_GE(ms_since(t0), 900.0);
  EXPECT_EQ(server.stats().dropped_idle, 1u);
  close(fd);
}

}  // namespace
}  // namespace headloc
