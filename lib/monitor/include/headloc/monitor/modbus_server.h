// Modbus TCP server for the PLC (libmodbus), on its own thread. Register map (0-based addresses;
// mbpoll's -r is 1-based, so `mbpoll -m tcp -a 1 -r 1 -c 4 -t 4 -1 -p PORT 127.0.0.1` reads 0..3):
//
//   holding registers (function 3, read only):
//     0  state: 0 CLEAR, 1 WARNING, 2 SLOW, 3 STOP, 4 FAULT
//     1  nearest person's floor distance to the hazard, mm (65535 = nobody seen)
//     2  fault bits 0..15 (FaultCode, safety_state.h)
//     3  heartbeat: +1 per processed frame, wraps at 65536 (a PLC must stop the robot when it
//        stops changing: the monitor or the link is dead)
//     4  fault bits 16..31
//     5  1 while STOP waits for a manual reset (restart interlock)
//     6  people seen
//   coils (function 1):
//     0  stop     (1 in STOP and FAULT)
//     1  slow     (1 in SLOW or stricter)
//     2  warning  (1 in WARNING or stricter)
//     3  run permit (1 only in CLEAR, WARNING, SLOW: the fail-safe 1 = OK signal)
//     8  reset request: the only writable address (function 5); the monitor consumes it
// Every other write is refused with exception 2 (illegal data address).
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <optional>
#include <thread>

#include "headloc/monitor/output_options.h"
#include "headloc/monitor/safety_state.h"

struct _modbus;
struct _modbus_mapping_t;

namespace headloc {

namespace modbus_map {
constexpr int kState = 0, kNearestMm = 1, kFaultsLow = 2, kHeartbeat = 3, kFaultsHigh = 4,
              kAwaitingReset = 5, kPeople = 6, kRegisters = 16;
constexpr int kCoilStop = 0, kCoilSlow = 1, kCoilWarning = 2, kCoilRunPermit = 3, kCoilReset = 8,
              kCoils = 16;
constexpr std::uint16_t kNobody = 65535;
}  // namespace modbus_map

struct ModbusSnapshot {
  SafetyState state = SafetyState::kFault;
  std::optional<double> nearest_m;
  std::uint32_t faults = 0;
  bool awaiting_reset = false;
  int people = 0;
};

class ModbusServer {
 public:
  // Binds and starts serving. Throws Error naming the address and port if it cannot bind.
  // Starts in FAULT (nothing is known safe yet).
  explicit ModbusServer(ModbusOptions options);
  ~ModbusServer();  // stops the thread and closes every socket
  ModbusServer(const ModbusServer&) = delete;
  ModbusServer& operator=(const ModbusServer&) = delete;

  // Sets the registers and coils and increments the heartbeat.
  void update(const ModbusSnapshot& snapshot);
  // Sets FAULT without touching the heartbeat (the watchdog: the pipeline is stuck).
  void force_fault(std::uint32_t fault_bits);
  // True once per reset written to coil 8 since the last call.
  bool take_reset_request();

  int port() const { return port_; }
  std::uint64_t requests() const { return requests_; }

 private:
  void serve();
  void apply_locked(const ModbusSnapshot& s);

  ModbusOptions options_;
  struct _modbus* ctx_ = nullptr;
  struct _modbus_mapping_t* map_ = nullptr;
  int server_fd_ = -1;
  int port_ = 0;
  std::mutex mutex_;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> requests_{0};
  std::uint16_t heartbeat_ = 0;
  std::thread thread_;
};

}  // namespace headloc
