#include "headloc/monitor/modbus_server.h"

#include <arpa/inet.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <vector>

#include "headloc/core/error.h"

namespace headloc {

using namespace modbus_map;

ModbusServer::ModbusServer(ModbusOptions options) : options_(std::move(options)) {
  options_.validate();
  ctx_ = modbus_new_tcp(options_.bind_address.c_str(), options_.port);
  if (!ctx_) throw Error("outputs.modbus: cannot create a Modbus TCP context");
  map_ = modbus_mapping_new(kCoils, 0, kRegisters, 0);
  if (!map_) {
    modbus_free(ctx_);
    throw Error("outputs.modbus: cannot allocate the register map");
  }
  server_fd_ = modbus_tcp_listen(ctx_, options_.max_clients);
  if (server_fd_ < 0) {
    const std::string why = modbus_strerror(errno);
    modbus_mapping_free(map_);
    modbus_free(ctx_);
    throw Error("outputs.modbus: cannot listen on " + options_.bind_address + ":" +
                std::to_string(options_.port) + ": " + why +
                (options_.port < 1024 ? " (ports below 1024 need CAP_NET_BIND_SERVICE)" : ""));
  }
  sockaddr_in addr{};
  socklen_t len = sizeof(addr);
  port_ = getsockname(server_fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0
              ? ntohs(addr.sin_port)
              : options_.port;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    apply_locked(ModbusSnapshot{});
  }
  thread_ = std::thread([this] { serve(); });
}

ModbusServer::~ModbusServer() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (server_fd_ >= 0) close(server_fd_);
  modbus_mapping_free(map_);
  modbus_free(ctx_);
}

void ModbusServer::apply_locked(const ModbusSnapshot& s) {
  const int state = static_cast<int>(s.state);
  map_->tab_registers[kState] = static_cast<std::uint16_t>(state);
  std::uint16_t mm = kNobody;
  if (s.nearest_m && std::isfinite(*s.nearest_m))
    mm = static_cast<std::uint16_t>(std::clamp(std::lround(*s.nearest_m * 1000.0), 0L, 65534L));
  map_->tab_registers[kNearestMm] = mm;
  map_->tab_registers[kFaultsLow] = static_cast<std::uint16_t>(s.faults & 0xffffu);
  map_->tab_registers[kFaultsHigh] = static_cast<std::uint16_t>(s.faults >> 16);
  map_->tab_registers[kAwaitingReset] = s.awaiting_reset ? 1 : 0;
  map_->tab_registers[kPeople] = static_cast<std::uint16_t>(std::clamp(s.people, 0, 65535));
  map_->tab_registers[kHeartbeat] = heartbeat_;
  map_->tab_bits[kCoilStop] = commands_stop(s.state) ? 1 : 0;
  map_->tab_bits[kCoilSlow] = strictness(s.state) >= strictness(SafetyState::kSlow) ? 1 : 0;
  map_->tab_bits[kCoilWarning] = strictness(s.state) >= strictness(SafetyState::kWarning) ? 1 : 0;
  map_->tab_bits[kCoilRunPermit] = commands_stop(s.state) ? 0 : 1;
}

void ModbusServer::update(const ModbusSnapshot& snapshot) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++heartbeat_;
  apply_locked(snapshot);
}

void ModbusServer::force_fault(std::uint32_t fault_bits) {
  std::lock_guard<std::mutex> lock(mutex_);
  ModbusSnapshot s;
  s.state = SafetyState::kFault;
  s.faults = fault_bits;
  apply_locked(s);
}

bool ModbusServer::take_reset_request() {
  std::lock_guard<std::mutex> lock(mutex_);
  const bool requested = map_->tab_bits[kCoilReset] != 0;
  map_->tab_bits[kCoilReset] = 0;
  return requested;
}

void ModbusServer::serve() {
  std::vector<int> clients;
  std::vector<std::uint8_t> query(MODBUS_TCP_MAX_ADU_LENGTH);
  const int header = modbus_get_header_length(ctx_);
  while (!stop_) {
    fd_set set;
    FD_ZERO(&set);
    FD_SET(server_fd_, &set);
    int max_fd = server_fd_;
    for (int fd : clients) {
      FD_SET(fd, &set);
      max_fd = std::max(max_fd, fd);
    }
    timeval tv{0, 50 * 1000};  // wake up to notice stop_
    const int ready = select(max_fd + 1, &set, nullptr, nullptr, &tv);
    if (ready <= 0) continue;
    if (FD_ISSET(server_fd_, &set)) {
      const int fd = accept(server_fd_, nullptr, nullptr);
      if (fd >= 0) {
        if (static_cast<int>(clients.size()) >= options_.max_clients)
          close(fd);
        else
          clients.push_back(fd);
      }
    }
    for (auto it = clients.begin(); it != clients.end();) {
      const int fd = *it;
      if (!FD_ISSET(fd, &set)) {
        ++it;
        continue;
      }
      modbus_set_socket(ctx_, fd);
      const int rc = modbus_receive(ctx_, query.data());
      if (rc == -1) {
        close(fd);
        it = clients.erase(it);
        continue;
      }
      if (rc > 0) {
        ++requests_;
        const int function = query[header];
        const int address = (query[header + 1] << 8) | query[header + 2];
        const bool write = function == 5 || function == 6 || function == 15 || function == 16 ||
                           function == 22 || function == 23;
        std::lock_guard<std::mutex> lock(mutex_);
        if (write && !(function == 5 && address == kCoilReset))
          modbus_reply_exception(ctx_, query.data(), MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS);
        else
          modbus_reply(ctx_, query.data(), rc, map_);
      }
      ++it;
    }
  }
  for (int fd : clients) close(fd);
}

}  // namespace headloc
