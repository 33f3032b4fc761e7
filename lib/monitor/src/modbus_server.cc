#include "headloc/monitor/modbus_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "headloc/core/error.h"

namespace headloc {

using namespace modbus_map;
using Clock = std::chrono::steady_clock;

namespace {

// Modbus TCP (Modbus Messaging on TCP/IP Implementation Guide v1.0b): a 7-byte MBAP header
// (transaction id, protocol id 0, length of what follows, unit id), then the PDU (function code
// and data). The length counts the unit id and the PDU: 2 to 254.
constexpr std::size_t kMbapSize = 7;
constexpr std::size_t kMaxAdu = 260;
constexpr int kMaxLength = 254;
// A client's receive buffer holds at most two requests' worth: what does not fit stays in the
// kernel until the requests in it are handled.
constexpr std::size_t kReceiveBuffer = 2 * kMaxAdu;
// Requests handled per client per round, so that a flooding client cannot starve the others.
constexpr int kRequestsPerRound = 8;
// The kernel send buffer of a client connection (fixed, so that a stuck client is found after
// a bounded amount of replies). The kernel counts each small reply with its buffer overhead
// (about 1 KiB), so this holds several hundred outstanding replies: far more than a PLC, which
// waits for each reply, or a client pipelining requests ever has; a client that lets it fill has
// stopped reading and is dropped.
constexpr int kSendBuffer = 256 * 1024;
constexpr int kMaxAcceptsPerRound = 16;
// The longest poll wait: how soon the thread notices stop_ (and the timeouts).
constexpr int kPollMs = 50;

constexpr std::uint8_t kExIllegalFunction = 0x01, kExIllegalAddress = 0x02, kExIllegalValue = 0x03,
                       kExGatewayTargetFailed = 0x0b;

std::uint16_t be16(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

void put16(std::vector<std::uint8_t>& out, std::uint16_t v) {
  out.push_back(static_cast<std::uint8_t>(v >> 8));
  out.push_back(static_cast<std::uint8_t>(v & 0xff));
}

bool parse_ipv4(const std::string& text, in_addr* out) {
  return inet_pton(AF_INET, text.c_str(), out) == 1;
}

}  // namespace

bool is_loopback_ipv4(const std::string& address) {
  in_addr a{};
  return parse_ipv4(address, &a) && (ntohl(a.s_addr) >> 24) == 127;
}

std::string modbus_remote_warning(const ModbusOptions& options) {
  if (is_loopback_ipv4(options.bind_address)) return "";
  return "warning: outputs.modbus listens on " + options.bind_address +
         " (allow_remote: true): anyone who can reach it on that network can read the cell's "
         "safety state and write the reset coil and the robot speed. Modbus TCP has no "
         "authentication: restrict it "
         "with a firewall and set outputs.modbus.reset_client_address to the PLC's address" +
         (options.reset_client_address.empty() ? " (not set now: any client may reset)" : "");
}

struct ModbusServer::Client {
  int fd = -1;
  std::uint64_t id = 0;
  std::uint32_t address = 0;  // network order
  std::string address_text;
  int port = 0;
  std::vector<std::uint8_t> rx;     // received bytes not handled yet
  Clock::time_point last_request;   // the last complete request, or the connection
  Clock::time_point partial_since;  // the first byte of the incomplete request in rx
  bool served = false;              // has completed at least one request
};

ModbusServer::ModbusServer(ModbusOptions options) : options_(std::move(options)) {
  options_.validate();
  if (!options_.reset_client_address.empty()) {
    in_addr a{};
    parse_ipv4(options_.reset_client_address, &a);
    reset_address_ = a.s_addr;
  }
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(options_.port));
  parse_ipv4(options_.bind_address, &addr.sin_addr);
  const std::string where = options_.bind_address + ":" + std::to_string(options_.port);
  server_fd_ = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (server_fd_ < 0)
    throw Error("outputs.modbus: cannot create a socket for " + where + ": " +
                std::strerror(errno));
  const int one = 1;
  setsockopt(server_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  if (bind(server_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      listen(server_fd_, 16) != 0) {
    const std::string why = std::strerror(errno);
    close(server_fd_);
    throw Error("outputs.modbus: cannot listen on " + where + ": " + why +
                (options_.port > 0 && options_.port < 1024
                     ? " (ports below 1024 need CAP_NET_BIND_SERVICE)"
                     : ""));
  }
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
}

void ModbusServer::apply_locked(const ModbusSnapshot& s) {
  auto& r = published_.registers;
  auto& c = published_.coils;
  r[kState] = static_cast<std::uint16_t>(static_cast<int>(s.state));
  std::uint16_t mm = kNobody;
  if (s.nearest_m && std::isfinite(*s.nearest_m))
    mm = static_cast<std::uint16_t>(std::clamp(std::lround(*s.nearest_m * 1000.0), 0L, 65534L));
  r[kNearestMm] = mm;
  r[kFaultsLow] = static_cast<std::uint16_t>(s.faults & 0xffffu);
  r[kFaultsHigh] = static_cast<std::uint16_t>(s.faults >> 16);
  r[kAwaitingReset] = s.awaiting_reset ? 1 : 0;
  r[kPeople] = static_cast<std::uint16_t>(std::clamp(s.people, 0, 65535));
  r[kNotFacingInSlowStop] =
      s.not_facing_in_slow_stop
          ? static_cast<std::uint16_t>(std::clamp(*s.not_facing_in_slow_stop, 0, 65534))
          : kNobody;
  r[kHeartbeat] = heartbeat_;
  c[kCoilStop] = commands_stop(s.state) ? 1 : 0;
  c[kCoilSlow] = strictness(s.state) >= strictness(SafetyState::kSlow) ? 1 : 0;
  c[kCoilWarning] = strictness(s.state) >= strictness(SafetyState::kWarning) ? 1 : 0;
  c[kCoilRunPermit] = commands_stop(s.state) ? 0 : 1;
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

std::optional<ResetRequest> ModbusServer::take_reset_request() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::optional<ResetRequest> r;
  r.swap(pending_[0]);
  return r;
}

std::optional<ResetRequest> ModbusServer::take_relearn_request() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::optional<ResetRequest> r;
  r.swap(pending_[1]);
  return r;
}

ModbusStats ModbusServer::stats() const {
  ModbusStats s;
  s.requests = requests_;
  s.accepted = accepted_;
  s.clients = clients_;
  s.dropped_stuck = dropped_stuck_;
  s.dropped_slow = dropped_slow_;
  s.dropped_idle = dropped_idle_;
  s.dropped_for_new = dropped_for_new_;
  s.dropped_bad_frame = dropped_bad_frame_;
  s.wrong_unit = wrong_unit_;
  s.refused_resets = refused_resets_;
  s.resets = resets_;
  s.relearns = relearns_;
  s.void_presses = void_presses_;
  s.robot_writes = robot_writes_;
  s.refused_robot_writes = refused_robot_writes_;
  return s;
}

std::optional<RobotRegisters> ModbusServer::robot_registers() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (robot_written_ != 3u) return std::nullopt;
  return RobotRegisters{published_.registers[kRobotSpeedMmS],
                        published_.registers[kRobotHeartbeat]};
}

std::vector<std::uint8_t> ModbusServer::write_registers(const Client& client,
                                                        const std::uint8_t* pdu,
                                                        std::size_t pdu_size) {
  const std::uint8_t function = pdu[0];
  std::vector<std::uint8_t> out;
  auto exception = [&](std::uint8_t code) {
    out.push_back(static_cast<std::uint8_t>(function | 0x80));
    out.push_back(code);
    return out;
  };
  // Function 6: address, value. Function 16: address, quantity, byte count, values; the Modbus
  // application protocol's limits (1 to 123 registers, byte count = 2 x quantity), and the PDU
  // exactly that long (a short or padded request writes nothing).
  if (pdu_size < 5) return exception(kExIllegalValue);
  const std::uint16_t address = be16(pdu + 1);
  std::uint16_t quantity = 1;
  const std::uint8_t* values = pdu + 3;
  if (function == 6) {
    if (pdu_size != 5) return exception(kExIllegalValue);
  } else {
    quantity = be16(pdu + 3);
    if (pdu_size < 6 || quantity < 1 || quantity > 123 || pdu[5] != 2 * quantity ||
        pdu_size != 6u + pdu[5])
      return exception(kExIllegalValue);
    values = pdu + 6;
  }
  if (address < kRobotSpeedMmS || address + quantity > kRobotHeartbeat + 1)
    return exception(kExIllegalAddress);
  if (reset_address_ && client.address != *reset_address_) {
    ++refused_robot_writes_;
    return exception(kExIllegalAddress);
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (int i = 0; i < quantity; ++i) {
      published_.registers[address + i] = be16(values + 2 * i);
      robot_written_ |= 1u << (address + i - kRobotSpeedMmS);
    }
  }
  ++robot_writes_;
  out.insert(out.end(), pdu, pdu + 5);  // 6 echoes address and value; 16 address and quantity
  return out;
}

void ModbusServer::write_press_coil(Client& client, int slot, bool on) {
  const auto now = Clock::now();
  const auto i = static_cast<std::size_t>(slot);
  if (on) {
    // A press is the step 0 -> 1; rewriting 1 (a held button, a PLC writing every cycle) is
    // not a new press.
    if (!coil_on_[i]) {
      coil_on_[i] = true;
      pressed_by_[i] = client.id;
      pressed_at_[i] = now;
    }
    return;
  }
  if (!coil_on_[i]) return;  // 0 again: nothing pressed
  coil_on_[i] = false;
  const double press_ms = std::chrono::duration<double, std::milli>(now - pressed_at_[i]).count();
  if (pressed_by_[i] != client.id || press_ms > options_.reset_max_press_ms) {
    ++void_presses_;  // released by another connection, or held like a stuck button
    return;
  }
  ResetRequest r;
  r.client_address = client.address_text;
  r.client_port = client.port;
  r.press_ms = press_ms;
  ++(slot == 0 ? resets_ : relearns_);
  std::lock_guard<std::mutex> lock(mutex_);
  pending_[i] = std::move(r);
}

std::vector<std::uint8_t> ModbusServer::reply_pdu(Client& client, const std::uint8_t* adu,
                                                  std::size_t size) {
  const std::uint8_t unit = adu[6];
  const std::uint8_t* pdu = adu + kMbapSize;
  const std::size_t pdu_size = size - kMbapSize;
  const std::uint8_t function = pdu[0];
  std::vector<std::uint8_t> out;
  auto exception = [&](std::uint8_t code) {
    out.push_back(static_cast<std::uint8_t>(function | 0x80));
    out.push_back(code);
    return out;
  };
  if (unit != options_.unit_id) {
    ++wrong_unit_;
    return exception(kExGatewayTargetFailed);
  }
  if (function != 1 && function != 3 && function != 5 && function != 6 && function != 16)
    return exception(kExIllegalFunction);
  if (function == 6 || function == 16) return write_registers(client, pdu, pdu_size);
  if (pdu_size != 5) return exception(kExIllegalValue);
  const std::uint16_t address = be16(pdu + 1);
  const std::uint16_t value = be16(pdu + 3);  // quantity, or the coil value for function 5
  if (function == 5) {
    if (value != 0xff00 && value != 0x0000) return exception(kExIllegalValue);
    if (address != kCoilReset && address != kCoilRelearn) return exception(kExIllegalAddress);
    if (reset_address_ && client.address != *reset_address_) {
      ++refused_resets_;
      return exception(kExIllegalAddress);
    }
    write_press_coil(client, address == kCoilReset ? 0 : 1, value == 0xff00);
    out.insert(out.end(), pdu, pdu + 5);  // the reply echoes the request
    return out;
  }
  const int limit = function == 1 ? 2000 : 125;
  const int count = function == 1 ? kCoils : kRegisters;
  if (value < 1 || value > limit) return exception(kExIllegalValue);
  if (address + value > count) return exception(kExIllegalAddress);
  Registers now;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    now = published_;
  }
  now.coils[kCoilReset] = coil_on_[0] ? 1 : 0;
  now.coils[kCoilRelearn] = coil_on_[1] ? 1 : 0;
  out.push_back(function);
  if (function == 1) {
    const int bytes = (value + 7) / 8;
    out.push_back(static_cast<std::uint8_t>(bytes));
    for (int b = 0; b < bytes; ++b) {
      std::uint8_t packed = 0;
      for (int i = 0; i < 8 && b * 8 + i < value; ++i)
        if (now.coils[address + b * 8 + i]) packed |= static_cast<std::uint8_t>(1u << i);
      out.push_back(packed);
    }
  } else {
    out.push_back(static_cast<std::uint8_t>(2 * value));
    for (int i = 0; i < value; ++i) put16(out, now.registers[address + i]);
  }
  return out;
}

void ModbusServer::drop(Client& client) {
  if (client.fd < 0) return;
  close(client.fd);
  client.fd = -1;
  // A press whose connection is gone can no longer be released: it resets nothing.
  for (std::size_t i = 0; i < coil_on_.size(); ++i)
    if (coil_on_[i] && pressed_by_[i] == client.id) coil_on_[i] = false;
}

// Answers up to kRequestsPerRound complete requests buffered from one client (a malformed frame
// or a client that stopped reading is dropped).
void ModbusServer::answer_requests(Client& c, Clock::time_point now) {
  for (int handled = 0; c.fd >= 0 && handled < kRequestsPerRound; ++handled) {
    if (c.rx.size() < kMbapSize) break;
    const int length = be16(c.rx.data() + 4);
    if (be16(c.rx.data() + 2) != 0 || length < 2 || length > kMaxLength) {
      ++dropped_bad_frame_;  // not Modbus TCP: no way to find the next frame
      drop(c);
      break;
    }
    const std::size_t size = 6u + static_cast<std::size_t>(length);
    if (c.rx.size() < size) break;  // incomplete: wait for the rest, up to the deadline
    // The reply: the request's MBAP header with the reply's length, then the reply PDU.
    const std::vector<std::uint8_t> pdu = reply_pdu(c, c.rx.data(), size);
    std::vector<std::uint8_t> reply(c.rx.begin(), c.rx.begin() + kMbapSize);
    reply[4] = static_cast<std::uint8_t>((pdu.size() + 1) >> 8);
    reply[5] = static_cast<std::uint8_t>((pdu.size() + 1) & 0xff);
    reply.insert(reply.end(), pdu.begin(), pdu.end());
    ++requests_;
    c.rx.erase(c.rx.begin(), c.rx.begin() + static_cast<std::ptrdiff_t>(size));
    c.last_request = now;
    c.served = true;
    if (!c.rx.empty()) c.partial_since = now;
    const std::size_t length_out = reply.size();
    const ssize_t sent = send(c.fd, reply.data(), length_out, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (sent != static_cast<ssize_t>(length_out)) {
      ++dropped_stuck_;  // it stopped reading (or is gone): never wait for it
      drop(c);
    }
  }
}

// Accepts up to kMaxAcceptsPerRound new clients; at max_clients the one idle the longest (never
// served first) makes room. Out of file descriptors: accepting pauses for 100 ms.
void ModbusServer::accept_clients(std::vector<Client>& clients, std::uint64_t& next_id,
                                  Clock::time_point& accept_paused_until) {
  for (int k = 0; k < kMaxAcceptsPerRound; ++k) {
    sockaddr_in peer{};
    socklen_t len = sizeof(peer);
    const int fd =
        accept4(server_fd_, reinterpret_cast<sockaddr*>(&peer), &len, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM)
        accept_paused_until = Clock::now() + std::chrono::milliseconds(100);
      break;
    }
    ++accepted_;
    if (static_cast<int>(clients.size()) >= options_.max_clients) {
      // Full: drop the client idle the longest, never-served ones first (a connection that
      // never sent a request is the cheapest attack), so that idle connections cannot lock
      // the PLC out.
      auto victim =
          std::min_element(clients.begin(), clients.end(), [](const Client& a, const Client& b) {
            if (a.served != b.served) return !a.served;
            return a.last_request < b.last_request;
          });
      ++dropped_for_new_;
      drop(*victim);
      clients.erase(victim);
    }
    const int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &kSendBuffer, sizeof(kSendBuffer));
    Client c;
    c.fd = fd;
    c.id = next_id++;
    c.address = peer.sin_addr.s_addr;
    char text[INET_ADDRSTRLEN] = {};
    inet_ntop(AF_INET, &peer.sin_addr, text, sizeof(text));
    c.address_text = text;
    c.port = ntohs(peer.sin_port);
    c.last_request = c.partial_since = Clock::now();  // idle since it connected
    c.rx.reserve(kReceiveBuffer);
    clients.push_back(std::move(c));
  }
}

void ModbusServer::serve() {
  std::vector<Client> clients;
  std::uint64_t next_id = 1;
  const auto partial_limit = std::chrono::milliseconds(options_.client_timeout_ms);
  const auto idle_limit = std::chrono::seconds(options_.idle_timeout_s);
  std::vector<pollfd> fds;
  // Out of file descriptors: the listening socket stays readable, so it is left out of the poll
  // for a while instead of spinning on it.
  Clock::time_point accept_paused_until;
  auto complete = [](const Client& c) {
    return c.rx.size() >= kMbapSize && c.rx.size() >= 6u + be16(c.rx.data() + 4);
  };

  while (!stop_) {
    // Wait until a socket is ready, the next deadline, or kPollMs; at once if a client still
    // has complete requests buffered (it had more than kRequestsPerRound).
    const auto now0 = Clock::now();
    auto wake = now0 + std::chrono::milliseconds(kPollMs);
    bool buffered = false;
    for (const Client& c : clients) {
      wake = std::min(wake, c.last_request + idle_limit);
      if (complete(c))
        buffered = true;
      else if (!c.rx.empty())
        wake = std::min(wake, c.partial_since + partial_limit);
    }
    const int timeout_ms =
        buffered ? 0
                 : static_cast<int>(std::max<std::int64_t>(
                       0, std::chrono::ceil<std::chrono::milliseconds>(wake - now0).count()));
    fds.clear();
    fds.push_back({server_fd_, POLLIN, 0});
    for (const Client& c : clients) {
      // A full receive buffer is read again once its requests are handled.
      const short events = c.rx.size() < kReceiveBuffer ? POLLIN : 0;
      fds.push_back({c.fd, events, 0});
    }
    if (now0 < accept_paused_until) fds[0].events = 0;
    if (poll(fds.data(), fds.size(), timeout_ms) < 0) {
      // EINTR, or out of memory for a moment: try again (the PLC sees late replies, never a
      // silently dead server thread).
      std::this_thread::sleep_for(std::chrono::milliseconds(errno == EINTR ? 0 : 10));
      continue;
    }
    const auto now = Clock::now();

    for (std::size_t i = 0; i < clients.size(); ++i) {
      Client& c = clients[i];
      const short revents = fds[i + 1].revents;
      if (revents & (POLLERR | POLLNVAL)) {
        drop(c);
        continue;
      }
      if (revents & (POLLIN | POLLHUP)) {
        std::uint8_t buffer[kReceiveBuffer];
        const ssize_t n = recv(c.fd, buffer, kReceiveBuffer - c.rx.size(), MSG_DONTWAIT);
        if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
          drop(c);  // closed by the client, or reset
          continue;
        }
        if (n > 0) {
          if (c.rx.empty()) c.partial_since = now;
          c.rx.insert(c.rx.end(), buffer, buffer + n);
        }
      }
      answer_requests(c, now);
      if (c.fd < 0) continue;
      if (!c.rx.empty() && !complete(c) && now - c.partial_since > partial_limit) {
        ++dropped_slow_;
        drop(c);
      } else if (now - c.last_request > idle_limit) {
        ++dropped_idle_;
        drop(c);
      }
    }
    clients.erase(
        std::remove_if(clients.begin(), clients.end(), [](const Client& c) { return c.fd < 0; }),
        clients.end());

    if (fds[0].revents & POLLIN) accept_clients(clients, next_id, accept_paused_until);
    clients_ = static_cast<int>(clients.size());
  }
  for (Client& c : clients) drop(c);
  clients_ = 0;
}

}  // namespace headloc
