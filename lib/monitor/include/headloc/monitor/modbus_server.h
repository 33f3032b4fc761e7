// Modbus TCP server for the PLC, on its own thread. Register map (0-based addresses;
// mbpoll's -r is 1-based, so `mbpoll -m tcp -a 1 -r 1 -c 4 -t 4 -1 -p PORT 127.0.0.1` reads 0..3):
//
//   holding registers (function 3 reads them all; functions 6 and 16 write 10 and 11 only):
//     0  state: 0 CLEAR, 1 WARNING, 2 SLOW, 3 STOP, 4 FAULT
//     1  nearest person's floor distance to the hazard, mm (65535 = nobody seen)
//     2  fault bits 0..15 (FaultCode, safety_state.h)
//     3  heartbeat: +1 per processed frame, wraps at 65536 (a PLC must stop the robot when it
//        stops changing: the monitor or the link is dead)
//     4  fault bits 16..31
//     5  1 while STOP waits for a manual reset (restart interlock)
//     6  people seen
//     7  attention (config.attention): people in a slow or stop zone who do not face the hazard
//        (away or unknown, attention.h); 65535 while attention is off
//    10  robot speed, mm/s: WRITTEN BY THE PLC (dynamic separation, separation.h)
//    11  robot heartbeat: WRITTEN BY THE PLC, changed (+1) at least every
//        separation.speed_timeout_s; unchanged for longer, the robot's maximum speed is used.
//        Write 10 and 11 in one function 16 request (`mbpoll -m tcp -a 1 -t 4 -r 11 -p PORT
//        127.0.0.1 SPEED HEARTBEAT`); both read back as written. Until both were written once,
//        nothing is taken from them (robot_registers() is empty).
//   coils (function 1):
//     0  stop     (1 in STOP and FAULT)
//     1  slow     (1 in SLOW or stricter)
//     2  warning  (1 in WARNING or stricter)
//     3  run permit (1 only in CLEAR, WARNING, SLOW: the fail-safe 1 = OK signal)
//     8  reset: written 1 (press) then 0 (release) by the PLC (function 5). A reset is requested
//        once per press and release, on the release, and only if the press came from the same
//        connection and lasted at most reset_max_press_ms: a coil held at 1 (rewritten 1 again
//        and again) never resets.
//     9  relearn background: pressed and released like coil 8, under the same rules (the same
//        connection, at most reset_max_press_ms, reset_client_address if set); asks the monitor
//        to re-learn the empty cell's background (Monitor::request_relearn: FAULT while it
//        learns, refused while rig_moved is active).
// Functions 1, 3, 5, 6 and 16 only: any other function gets exception 1; an address outside the
// map, a write to any coil but 8 and 9 or to any register but 10 and 11, or a write from another
// client address than reset_client_address (when set: coils and registers alike) exception 2; a
// bad quantity (function 16: 1 to 123 registers, the byte count twice that and the PDU exactly
// that long), coil value or PDU length exception 3. Only the
// configured unit id is served; a request for another unit id (0 and 255 included, unless
// configured) gets exception 0x0B, "gateway target device failed to respond", which is what the
// Modbus TCP implementation guide has a gateway answer for a unit it cannot reach: the PLC sees a
// clear error at once instead of a timeout, and nothing is read or written.
//
// Threads: update(), force_fault() and robot_registers() (frame loop, watchdog) only copy a few
// registers under a mutex that the server thread holds only to copy them in or back; no lock is
// held across a socket call. The server thread does its own MBAP framing on non-blocking sockets
// (one receive buffer per client; a request is handled only once complete), so a client that drips
// bytes, stops reading or sits idle cannot hold it: see ModbusOptions for the timeouts and the
// client cap.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "headloc/monitor/output_options.h"
#include "headloc/monitor/safety_state.h"

namespace headloc {

namespace modbus_map {
constexpr int kState = 0, kNearestMm = 1, kFaultsLow = 2, kHeartbeat = 3, kFaultsHigh = 4,
              kAwaitingReset = 5, kPeople = 6, kNotFacingInSlowStop = 7, kRobotSpeedMmS = 10,
              kRobotHeartbeat = 11, kRegisters = 16;
constexpr int kCoilStop = 0, kCoilSlow = 1, kCoilWarning = 2, kCoilRunPermit = 3, kCoilReset = 8,
              kCoilRelearn = 9, kCoils = 16;
constexpr std::uint16_t kNobody = 65535;
}  // namespace modbus_map

struct ModbusSnapshot {
  SafetyState state = SafetyState::kFault;
  std::optional<double> nearest_m;
  std::uint32_t faults = 0;
  bool awaiting_reset = false;  // register 5: STOP (or FAULT) waits for a manual reset
  int people = 0;
  // Register 7: attention on, the people in a slow or stop zone not facing the hazard; nullopt
  // (65535) while attention is off.
  std::optional<int> not_facing_in_slow_stop;
};

// A reset pressed and released on coil 8 (the run loop hands it to the state machine, which
// accepts it only when the hold time passed without a stop demand or a fault, and logs it).
struct ResetRequest {
  std::string client_address;  // IPv4 address of the client that pressed and released
  int client_port = 0;
  double press_ms = 0;  // how long the coil was held at 1
};

// The robot registers as the PLC wrote them (RobotSpeedWatch::update takes them).
struct RobotRegisters {
  std::uint16_t speed_mm_s = 0;
  std::uint16_t heartbeat = 0;
};

// Counters since start (for the metrics and the tests).
struct ModbusStats {
  std::uint64_t requests = 0;              // complete requests handled (exceptions included)
  std::uint64_t accepted = 0;              // connections accepted
  int clients = 0;                         // connected now
  std::uint64_t dropped_stuck = 0;         // a reply would have blocked: the client stopped reading
  std::uint64_t dropped_slow = 0;          // a request incomplete after client_timeout_ms
  std::uint64_t dropped_idle = 0;          // no request for idle_timeout_s
  std::uint64_t dropped_for_new = 0;       // the longest-idle client, dropped for a new connection
  std::uint64_t dropped_bad_frame = 0;     // not Modbus TCP (protocol id, length)
  std::uint64_t wrong_unit = 0;            // requests for another unit id (exception 0x0B)
  std::uint64_t refused_resets = 0;        // reset/relearn writes from another client address
  std::uint64_t resets = 0;                // reset requests produced (press and release)
  std::uint64_t relearns = 0;              // relearn requests produced (coil 9)
  std::uint64_t void_presses = 0;          // releases after a press too long or from elsewhere
  std::uint64_t robot_writes = 0;          // accepted writes of registers 10 and 11
  std::uint64_t refused_robot_writes = 0;  // writes of 10 and 11 from another client address
};

class ModbusServer {
 public:
  // Binds and starts serving. Throws OptionError for invalid options (a non-loopback
  // bind_address without allow_remote included) and Error naming the address and port if it
  // cannot bind. Starts in FAULT (nothing is known safe yet).
  explicit ModbusServer(ModbusOptions options);
  ~ModbusServer();  // stops the thread and closes every socket
  ModbusServer(const ModbusServer&) = delete;
  ModbusServer& operator=(const ModbusServer&) = delete;

  // Sets the registers and coils and increments the heartbeat. Never waits for a client.
  void update(const ModbusSnapshot& snapshot);
  // Sets FAULT without touching the heartbeat (the watchdog: the pipeline is stuck).
  void force_fault(std::uint32_t fault_bits);
  // The reset pressed and released since the last call, if any (at most one is kept). Usable as
  // a bool: `if (auto r = server.take_reset_request())`.
  std::optional<ResetRequest> take_reset_request();
  // The same for coil 9, relearn background (a ResetRequest records who pressed it).
  std::optional<ResetRequest> take_relearn_request();
  // Registers 10 and 11 as last written; none until each was written at least once (a speed of
  // 0 that nobody wrote must never count as reported). Never waits for a client.
  std::optional<RobotRegisters> robot_registers();

  int port() const { return port_; }
  std::uint64_t requests() const { return requests_; }
  ModbusStats stats() const;

 private:
  struct Client;
  struct Registers {
    std::array<std::uint16_t, modbus_map::kRegisters> registers{};
    std::array<std::uint8_t, modbus_map::kCoils> coils{};
  };
  void serve();
  void answer_requests(Client& client, std::chrono::steady_clock::time_point now);
  void accept_clients(std::vector<Client>& clients, std::uint64_t& next_id,
                      std::chrono::steady_clock::time_point& accept_paused_until);
  void apply_locked(const ModbusSnapshot& s);
  // The reply PDU (function code and data, or an exception) to one complete request.
  std::vector<std::uint8_t> reply_pdu(Client& client, const std::uint8_t* adu, std::size_t size);
  // Functions 6 and 16: registers 10 and 11 only.
  std::vector<std::uint8_t> write_registers(const Client& client, const std::uint8_t* pdu,
                                            std::size_t pdu_size);
  // slot 0: coil 8 (reset), 1: coil 9 (relearn).
  void write_press_coil(Client& client, int slot, bool on);
  void drop(Client& client);

  ModbusOptions options_;
  int server_fd_ = -1;
  int port_ = 0;
  std::optional<std::uint32_t> reset_address_;  // network order; none = any client

  std::mutex mutex_;  // guards published_, heartbeat_, pending_ and robot_written_ only
  Registers published_;
  std::uint16_t heartbeat_ = 0;
  std::array<std::optional<ResetRequest>, 2> pending_;  // per press coil slot
  unsigned robot_written_ = 0;  // bit 0: register 10 written at least once, bit 1: register 11

  // Coils 8 and 9 as the server thread sees them (server thread only).
  std::array<bool, 2> coil_on_{};
  std::array<std::uint64_t, 2> pressed_by_{};  // id of the client that pressed
  std::array<std::chrono::steady_clock::time_point, 2> pressed_at_;

  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> requests_{0}, accepted_{0}, dropped_stuck_{0}, dropped_slow_{0},
      dropped_idle_{0}, dropped_for_new_{0}, dropped_bad_frame_{0}, wrong_unit_{0},
      refused_resets_{0}, resets_{0}, relearns_{0}, void_presses_{0}, robot_writes_{0},
      refused_robot_writes_{0};
  std::atomic<int> clients_{0};
  std::thread thread_;
};

}  // namespace headloc
