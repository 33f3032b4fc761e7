#include "headloc/monitor/view_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <linux/sockios.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <optional>
#include <string_view>
#include <thread>

#include "headloc/core/error.h"
#include "headloc/io/frame_source.h"
#include "headloc/monitor/live_view.h"

namespace headloc {

namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kBoundary = "headlocframe";

constexpr const char* kPage = R"(<!doctype html>
<html><head><meta charset="utf-8"><title>headloc-monitor</title>
<style>
body { font-family: sans-serif; background: #202020; color: #eee; margin: 1em; }
#state { font-size: 2em; padding: 0.2em 0.5em; display: inline-block; min-width: 12em; }
#details { font-family: monospace; margin: 0.5em 0; }
img { max-width: 100%; display: block; }
</style></head>
<body>
<div id="state" class="s">@STATE@</div>
<div id="details"></div>
<img src="/stream.mjpg@QUERY@" alt="live view">
<script>
const colours = {CLEAR: '#0a0', WARNING: '#ec0', SLOW: '#f80', STOP: '#d00', FAULT: '#d00'};
const state = document.getElementById('state');
state.style.background = colours[state.textContent] || '#d00';
async function tick() {
  try {
    const m = await (await fetch('/metrics@QUERY@', {cache: 'no-store'})).json();
    state.textContent = m.state + (m.nearest_m === null ? '' : '  nearest ' + m.nearest_m.toFixed(2) + ' m');
    state.style.background = colours[m.state] || '#d00';
    const r = m.latency_ms.response;
    document.getElementById('details').textContent =
        'fps ' + m.fps + '  response median ' + r.median + ' ms, p99 ' + r.p99 + ' ms  ' +
        (m.faults.length ? 'faults: ' + m.faults.join(', ') : '');
  } catch (e) {
    state.textContent = 'monitor unreachable';
    state.style.background = '#d00';
  }
}
setInterval(tick, 1000);
tick();
</script>
</body></html>
)";

bool ipv4(const std::string& s, in_addr* out) { return inet_pton(AF_INET, s.c_str(), out) == 1; }

std::int64_t ms_to_ns(int ms) { return static_cast<std::int64_t>(ms) * 1000000; }

// A new frame goes to a stream client only when less than this is still queued in its socket:
// a slow client gets fewer frames instead of an ever older picture.
constexpr int kMaxQueuedBytes = 64 * 1024;
constexpr std::size_t kMaxLingering = 64;  // refused connections being closed gracefully
constexpr int kLingerMs = 2000;            // how long a refused client may go on sending
constexpr std::size_t kMaxBuckets = 4096;  // client addresses remembered by the rate limit

// Writes to a non-blocking socket and drops a client that takes no data for `timeout`: progress
// is the socket's send queue (SIOCOUTQ: bytes not yet acknowledged by the peer) going down or
// being empty, so the deadline runs from when the client stopped taking data, however large the
// socket buffers are and however the writes are split.
class Sender {
 public:
  Sender(int fd, int timeout_ms, const std::atomic<bool>& stop)
      : fd_(fd), timeout_ns_(ms_to_ns(timeout_ms)), stop_(stop), progress_ns_(steady_now_ns()) {}

  // Bytes queued in the socket now (and notes the client's progress).
  int queued() {
    int q = 0;
    if (::ioctl(fd_, SIOCOUTQ, &q) != 0) q = 0;
    if (q == 0 || q < queued_) progress_ns_ = steady_now_ns();
    queued_ = q;
    return q;
  }
  // True when data waits and the client took none of it for the timeout.
  bool stalled() { return queued() > 0 && steady_now_ns() - progress_ns_ >= timeout_ns_; }

  // Everything or false (the client is gone, stalled, or the server stops).
  bool send(const void* data, std::size_t n) {
    const auto* p = static_cast<const char*>(data);
    while (n > 0) {
      if (stop_) return false;
      const ssize_t k = ::send(fd_, p, n, MSG_NOSIGNAL | MSG_DONTWAIT);
      if (k > 0) {
        p += k;
        n -= static_cast<std::size_t>(k);
        continue;
      }
      if (k < 0 && errno == EINTR) continue;
      if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
        pollfd pf{fd_, POLLOUT, 0};
        ::poll(&pf, 1, 100);
        if (stalled()) return false;
        continue;
      }
      return false;
    }
    queued();
    return true;
  }
  bool send(std::string_view s) { return send(s.data(), s.size()); }

 private:
  int fd_;
  std::int64_t timeout_ns_;
  const std::atomic<bool>& stop_;
  std::int64_t progress_ns_;
  int queued_ = 0;
};

const char* reason_phrase(int status) {
  switch (status) {
    case 200:
      return "OK";
    case 301:
      return "Moved Permanently";
    case 400:
      return "Bad Request";
    case 401:
      return "Unauthorized";
    case 404:
      return "Not Found";
    case 405:
      return "Method Not Allowed";
    case 408:
      return "Request Timeout";
    case 409:
      return "Conflict";
    case 411:
      return "Length Required";
    case 413:
      return "Content Too Large";
    case 415:
      return "Unsupported Media Type";
    case 417:
      return "Expectation Failed";
    case 429:
      return "Too Many Requests";
    case 431:
      return "Request Header Fields Too Large";
    case 500:
      return "Internal Server Error";
    case 503:
      return "Service Unavailable";
  }
  return "Error";
}

std::string head(int status, const std::string& content_type, std::size_t length,
                 const std::string& extra = "") {
  std::string h = "HTTP/1.1 " + std::to_string(status) + " " + reason_phrase(status) +
                  "\r\nContent-Type: " + content_type +
                  "\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n";
  if (length != std::string::npos) h += "Content-Length: " + std::to_string(length) + "\r\n";
  return h + extra + "Connection: close\r\n\r\n";
}

bool valid_method(std::string_view t) {
  if (t.empty()) return false;
  for (const char c : t)
    if (c < 'A' || c > 'Z') return false;
  return true;
}

bool token_char(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' ||
         c == '_' || c == '~' || c == '-';
}

// Compares in time independent of where the strings differ (no timing oracle for the token).
bool same_secret(std::string_view a, std::string_view b) {
  unsigned diff = a.size() == b.size() ? 0u : 1u;
  for (std::size_t i = 0; i < a.size(); ++i)
    diff |= static_cast<unsigned char>(a[i]) ^ static_cast<unsigned char>(b[i % b.size()]);
  return diff == 0 && !b.empty();
}

// The value of `name` in a query string (a=1&b=2), or nothing.
std::string query_value(std::string_view query, std::string_view name) {
  while (!query.empty()) {
    const std::size_t amp = query.find('&');
    const std::string_view item = query.substr(0, amp);
    if (item.size() > name.size() && item.substr(0, name.size()) == name &&
        item[name.size()] == '=')
      return std::string(item.substr(name.size() + 1));
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return "";
}

// The value of a header (case-insensitive name), trimmed, or nothing; *count (when given) is set to
// the number of lines with that name. request: the head only (up to its blank line).
std::string header_value(const std::string& request, std::string_view name, int* count = nullptr) {
  std::string first;
  if (count) *count = 0;
  std::size_t at = request.find("\r\n");
  while (at != std::string::npos && at + 2 < request.size()) {
    const std::size_t line = at + 2;
    const std::size_t end = request.find("\r\n", line);
    const std::string_view h(request.data() + line,
                             (end == std::string::npos ? request.size() : end) - line);
    if (h.size() > name.size() && h[name.size()] == ':' &&
        std::equal(name.begin(), name.end(), h.begin(), [](char a, char b) {
          return std::tolower(static_cast<unsigned char>(a)) ==
                 std::tolower(static_cast<unsigned char>(b));
        })) {
      std::string_view v = h.substr(name.size() + 1);
      while (!v.empty() && (v.front() == ' ' || v.front() == '\t')) v.remove_prefix(1);
      while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.remove_suffix(1);
      if (!count) return std::string(v);
      if ((*count)++ == 0) first = std::string(v);
    }
    at = end;
  }
  return first;
}

bool same_text_nocase(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) ==
                  std::tolower(static_cast<unsigned char>(y));
         });
}

// The bearer token of an Authorization header, or nothing.
std::string bearer_of(const std::string& head) {
  const std::string auth = header_value(head, "Authorization");
  return auth.size() > 7 && auth.compare(0, 7, "Bearer ") == 0 ? auth.substr(7) : "";
}

void validate_token(const std::string& token, const char* option) {
  const bool chars_ok = std::all_of(token.begin(), token.end(), token_char);
  require_option(chars_ok && token.size() >= 16 && token.size() <= 256, option,
                 "a token of " + std::to_string(token.size()) + " characters" +
                     (chars_ok ? "" : " with characters outside [A-Za-z0-9._~-]"),
                 "16 to 256 characters of A-Z a-z 0-9 . _ ~ -");
}

std::string address_text(std::uint32_t address) {
  in_addr a{};
  a.s_addr = htonl(address);
  char text[INET_ADDRSTRLEN] = {};
  ::inet_ntop(AF_INET, &a, text, sizeof(text));
  return text;
}

// A request line: METHOD SP TARGET SP HTTP/1.x, the target split at '?'.
struct RequestLine {
  std::string method, target, version, path, query;
};

std::optional<RequestLine> parse_request_line(const std::string& request) {
  const std::string line = request.substr(0, request.find("\r\n"));
  const std::size_t a = line.find(' ');
  const std::size_t b = a == std::string::npos ? a : line.find(' ', a + 1);
  RequestLine r;
  r.method = line.substr(0, a);
  r.target = a == std::string::npos ? "" : line.substr(a + 1, b - a - 1);
  r.version = b == std::string::npos ? "" : line.substr(b + 1);
  if (!valid_method(r.method) || r.target.empty() || r.target[0] != '/' ||
      r.target.find_first_of(" \t") != std::string::npos ||
      (r.version != "HTTP/1.1" && r.version != "HTTP/1.0"))
    return std::nullopt;
  const std::size_t q = r.target.find('?');
  r.path = r.target.substr(0, q);
  r.query = q == std::string::npos ? "" : r.target.substr(q + 1);
  return r;
}

// Frames are rendered while a viewer is registered.
struct Viewer {
  LiveView& v;
  explicit Viewer(LiveView& view) : v(view) { v.add_viewer(); }
  ~Viewer() { v.remove_viewer(); }
  Viewer(const Viewer&) = delete;
  Viewer& operator=(const Viewer&) = delete;
};

}  // namespace

bool is_loopback_address(const std::string& s) {
  in_addr a{};
  return ipv4(s, &a) && (ntohl(a.s_addr) >> 24) == 127;
}

void ViewServerOptions::validate() const {
  in_addr a{};
  require_option(ipv4(bind_address, &a), "--view-bind", "'" + bind_address + "'",
                 "an IPv4 address such as 127.0.0.1");
  const bool remote = !is_loopback_address(bind_address);
  require_option(!remote || allow_remote, "--view-bind", "'" + bind_address + "'",
                 "a loopback address (127.x.x.x); serving the camera picture and the metrics to "
                 "the network needs --view-allow-remote and a token (--view-token-file)");
  require_option(!remote || !token.empty(), "--view-token", "none",
                 "a token (--view-token or --view-token-file) when --view-bind is not a loopback "
                 "address");
  if (!token.empty()) validate_token(token, "--view-token");
  if (!write_token.empty()) validate_token(write_token, "view write_token");
  require_option(max_body_bytes <= (16u << 20), "view max_body_bytes",
                 std::to_string(max_body_bytes), "0 to 16777216 bytes");
  require_option(port >= 0 && port <= 65535, "--view-port", std::to_string(port),
                 "1 to 65535 (0: any free port)");
  require_option(max_clients >= 1 && max_clients <= 256, "view max_clients",
                 std::to_string(max_clients), "1 to 256");
  require_option(max_request_bytes >= 256 && max_request_bytes <= (1u << 20),
                 "view max_request_bytes", std::to_string(max_request_bytes), "256 to 1048576");
  require_option(request_timeout_ms >= 10 && request_timeout_ms <= 600000,
                 "view request_timeout_ms", std::to_string(request_timeout_ms), "10 to 600000 ms");
  require_option(send_timeout_ms >= 10 && send_timeout_ms <= 600000, "view send_timeout_ms",
                 std::to_string(send_timeout_ms), "10 to 600000 ms");
  require_option(snapshot_wait_ms >= 0, "view snapshot_wait_ms", std::to_string(snapshot_wait_ms),
                 ">= 0 ms");
  require_option(std::isfinite(rate_per_s) && rate_per_s >= 0.01 && rate_per_s <= 100000,
                 "view rate_per_s", std::to_string(rate_per_s), "0.01 to 100000");
  require_option(rate_burst >= 1 && rate_burst <= 1000000, "view rate_burst",
                 std::to_string(rate_burst), "1 to 1000000");
  require_option(metrics_cache_ms >= 0 && metrics_cache_ms <= 10000, "view metrics_cache_ms",
                 std::to_string(metrics_cache_ms), "0 to 10000 ms");
}

ViewServer::ViewServer(ViewServerOptions options, LiveView* view, ViewServerContent content)
    : options_(std::move(options)), view_(view), content_(std::move(content)) {
  options_.validate();
  const std::string where = options_.bind_address + ":" + std::to_string(options_.port);
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (listen_fd_ < 0)
    throw Error("view server: socket() failed: " + std::string(std::strerror(errno)));
  const int yes = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(options_.port));
  ipv4(options_.bind_address, &addr.sin_addr);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::listen(listen_fd_, 64) != 0) {
    const int err = errno;
    ::close(listen_fd_);
    throw Error("view server: cannot listen on " + where + ": " + std::strerror(err) +
                " (another program on that port? choose another with --view-port)");
  }
  socklen_t len = sizeof(addr);
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  if (::pipe2(wake_pipe_, O_CLOEXEC) != 0) {
    ::close(listen_fd_);
    throw Error("view server: pipe() failed: " + std::string(std::strerror(errno)));
  }
  accept_thread_ = std::thread([this] { accept_loop(); });
}

ViewServer::~ViewServer() { stop(); }

void ViewServer::stop() {
  if (stop_.exchange(true)) return;
  const char byte = 1;
  [[maybe_unused]] const ssize_t k = ::write(wake_pipe_[1], &byte, 1);
  if (accept_thread_.joinable()) accept_thread_.join();
  reap(true);
  ::close(listen_fd_);
  ::close(wake_pipe_[0]);
  ::close(wake_pipe_[1]);
}

void ViewServer::reap(bool all) {
  std::lock_guard<std::mutex> lock(clients_mutex_);
  for (auto it = client_list_.begin(); it != client_list_.end();) {
    Client& c = **it;
    if (all && !c.done) ::shutdown(c.fd, SHUT_RDWR);  // wakes a waiting poll
    if (all || c.done) {
      c.thread.join();
      ::close(c.fd);
      it = client_list_.erase(it);
    } else {
      ++it;
    }
  }
}

bool ViewServer::take_token(std::uint32_t address, std::int64_t now) {
  if (buckets_.size() >= kMaxBuckets) {
    // Forget the addresses whose bucket has refilled (they are as good as new).
    for (auto it = buckets_.begin(); it != buckets_.end();)
      it = static_cast<double>(now - it->second.at_ns) * 1e-9 * options_.rate_per_s >=
                   options_.rate_burst
               ? buckets_.erase(it)
               : std::next(it);
    if (buckets_.size() >= kMaxBuckets) buckets_.clear();
  }
  const double burst = options_.rate_burst;
  auto [it, fresh] = buckets_.try_emplace(address, Bucket{burst, now});
  Bucket& b = it->second;
  if (!fresh) {
    b.tokens =
        std::min(burst, b.tokens + static_cast<double>(now - b.at_ns) * 1e-9 * options_.rate_per_s);
    b.at_ns = now;
  }
  if (b.tokens < 1) return false;
  b.tokens -= 1;
  return true;
}

bool ViewServer::evict_oldest_head() {
  std::lock_guard<std::mutex> lock(clients_mutex_);
  Client* oldest = nullptr;
  for (const auto& c : client_list_)
    if (!c->done && c->phase == kHead && (!oldest || c->since_ns < oldest->since_ns))
      oldest = c.get();
  int expected = kHead;
  if (!oldest || !oldest->phase.compare_exchange_strong(expected, kEvicted)) return false;
  ::shutdown(oldest->fd, SHUT_RDWR);  // its thread sees the end at once and returns
  ++evicted_;
  return true;
}

void ViewServer::refuse(int fd, int status, const std::string& extra, const std::string& body) {
  ++requests_;
  ++rejected_;
  // Fits an empty socket buffer: never waits. Then FIN, and the connection stays open (read and
  // discarded) until the client closes or kLingerMs pass: closing with its request unread would
  // send a reset, and the client could lose the answer.
  const std::string answer = head(status, "text/plain", body.size(), extra) + body;
  [[maybe_unused]] const ssize_t k =
      ::send(fd, answer.data(), answer.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  ::shutdown(fd, SHUT_WR);
  if (lingering_.size() >= kMaxLingering) {
    ::close(lingering_.front().fd);
    lingering_.erase(lingering_.begin());
  }
  lingering_.push_back({fd, steady_now_ns() + ms_to_ns(kLingerMs)});
}

void ViewServer::linger_service(const std::vector<short>& revents, std::int64_t now) {
  char scratch[4096];
  std::vector<Lingering> keep;
  for (std::size_t i = 0; i < lingering_.size(); ++i) {
    const Lingering& l = lingering_[i];
    bool open = now < l.until_ns;
    if (open && i < revents.size() && revents[i] != 0) {
      while (true) {
        const ssize_t k = ::recv(l.fd, scratch, sizeof(scratch), MSG_DONTWAIT);
        if (k > 0) continue;
        if (k < 0 && errno == EINTR) continue;
        if (k == 0 || (errno != EAGAIN && errno != EWOULDBLOCK)) open = false;
        break;
      }
    }
    if (open)
      keep.push_back(l);
    else
      ::close(l.fd);
  }
  lingering_ = std::move(keep);
}

void ViewServer::accept_loop() {
  std::vector<pollfd> fds;
  while (!stop_) {
    fds.assign({{listen_fd_, POLLIN, 0}, {wake_pipe_[0], POLLIN, 0}});
    for (const Lingering& l : lingering_) fds.push_back({l.fd, POLLIN, 0});
    const int ready = ::poll(fds.data(), fds.size(), lingering_.empty() ? 500 : 100);
    reap(false);
    if (stop_ || (fds[1].revents & POLLIN)) break;
    std::vector<short> revents;
    for (std::size_t i = 2; i < fds.size(); ++i) revents.push_back(fds[i].revents);
    linger_service(revents, steady_now_ns());
    if (ready <= 0 || !(fds[0].revents & POLLIN)) continue;
    for (int n = 0; n < 64; ++n) {  // every pending connection, a bounded number per wake-up
      sockaddr_in peer{};
      socklen_t len = sizeof(peer);
      const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&peer), &len,
                               SOCK_CLOEXEC | SOCK_NONBLOCK);
      if (fd < 0) {
        // Out of descriptors (EMFILE, ENFILE) or memory: the pending connection stays queued and
        // poll reports it again at once; wait a little instead of spinning.
        if (errno != EINTR && errno != EAGAIN && errno != EWOULDBLOCK && errno != ECONNABORTED)
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        break;
      }
      admit(fd, ntohl(peer.sin_addr.s_addr));
    }
  }
  for (const Lingering& l : lingering_) ::close(l.fd);
  lingering_.clear();
}

void ViewServer::admit(int fd, std::uint32_t address) {
  const std::int64_t now = steady_now_ns();
  if (!take_token(address, now)) {
    ++rate_limited_;
    const int wait_s = static_cast<int>(std::ceil(1.0 / options_.rate_per_s));
    refuse(fd, 429, "Retry-After: " + std::to_string(std::max(1, wait_s)) + "\r\n",
           "too many requests from this address\n");
    return;
  }
  if (clients_ >= options_.max_clients) {
    // A slot held by a connection that has not sent its request yet (slowloris, or a client
    // about to be timed out anyway) goes to the new one. The evicted threads leave at once; the
    // threads are still bounded (twice max_clients at most).
    std::size_t threads = 0;
    {
      std::lock_guard<std::mutex> lock(clients_mutex_);
      threads = client_list_.size();
    }
    if (threads >= 2 * static_cast<std::size_t>(options_.max_clients) || !evict_oldest_head()) {
      refuse(fd, 503, "Retry-After: 2\r\n", "too many clients\n");
      return;
    }
  }
  auto client = std::make_unique<Client>();
  client->fd = fd;
  client->address = address;
  client->since_ns = now;
  ++clients_;
  Client* c = client.get();
  std::lock_guard<std::mutex> lock(clients_mutex_);
  client_list_.push_back(std::move(client));
  c->thread = std::thread([this, c] {
    serve(*c);
    // FIN now, so that the client sees the end at once; the descriptor itself is closed by
    // reap() after the join (its number cannot be reused while reap may still shut it down).
    ::shutdown(c->fd, SHUT_RDWR);
    --clients_;
    c->done = true;
  });
}

std::string ViewServer::metrics_body() {
  if (!content_.metrics_json) return "{}";
  // One snapshot per cache period, whatever the number of requests: a flood costs the metrics
  // lock (which the frame loop takes) nothing more. Server threads wait here, nobody else.
  std::lock_guard<std::mutex> lock(metrics_mutex_);
  const std::int64_t now = steady_now_ns();
  if (!metrics_valid_ || now - metrics_at_ns_ >= ms_to_ns(options_.metrics_cache_ms)) {
    metrics_cache_ = content_.metrics_json();
    metrics_at_ns_ = now;
    metrics_valid_ = true;
  }
  return metrics_cache_;
}

struct ViewServer::Exchange {
  ViewServer& server;
  Client& client;
  Sender out;
  std::string request;                       // the head, and whatever came after it
  std::size_t head_end = std::string::npos;  // where the head's blank line starts

  // Counts the answer (a rejection from 400 on) and sends it; HEAD leaves the body out.
  void answer(int status, const std::string& type, const std::string& body, bool with_body,
              const std::string& extra = "") {
    ++server.requests_;
    if (status >= 400) ++server.rejected_;
    out.send(head(status, type, body.size(), extra) + (with_body ? body : ""));
  }

  // The request line and headers, bounded in size, and in time from the connect (a client
  // dripping a byte at a time gets no longer). False when it was answered (431, 408) or is gone.
  bool read_head() {
    const ViewServerOptions& o = server.options_;
    const std::int64_t deadline = client.since_ns + ms_to_ns(o.request_timeout_ms);
    char buf[2048];
    while (head_end == std::string::npos) {
      if (client.phase == kEvicted) return false;
      if (request.size() > o.max_request_bytes) {
        answer(431, "text/plain", "request too large\n", true);
        return false;
      }
      const std::int64_t left_ms = (deadline - steady_now_ns()) / 1000000;
      if (left_ms <= 0 || server.stop_) {
        if (!server.stop_) answer(408, "text/plain", "request timeout\n", true);
        return false;
      }
      pollfd p{client.fd, POLLIN, 0};
      const int ready = ::poll(&p, 1, static_cast<int>(std::min<std::int64_t>(left_ms, 200)));
      if (ready < 0 && errno != EINTR) return false;
      if (ready <= 0) continue;
      const ssize_t k = ::recv(client.fd, buf, sizeof(buf), 0);
      if (k < 0 && (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK)) continue;
      if (k <= 0) return false;  // the client went away (or was evicted)
      request.append(buf, static_cast<std::size_t>(k));
      head_end = request.find("\r\n\r\n");
    }
    return true;
  }

  // GET and HEAD always; POST only with a handler and a write token (else 405).
  bool method_allowed(const std::string& method) {
    const bool writes = server.content_.handle && !server.options_.write_token.empty();
    if (method == "GET" || method == "HEAD" || (method == "POST" && writes)) return true;
    answer(405, "text/plain", writes ? "only GET, HEAD and POST\n" : "only GET and HEAD\n", true,
           writes ? "Allow: GET, HEAD, POST\r\n" : "Allow: GET, HEAD\r\n");
    return false;
  }

  // With a token configured, the request must carry it (or the write token): the suffix that
  // carries it into the page's links, or nothing when it was answered 401.
  std::optional<std::string> authorise(const std::string& query, const std::string& bearer,
                                       bool write_token) {
    const std::string& token = server.options_.token;
    if (token.empty()) return "";
    const std::string given = query_value(query, "token");
    if (!write_token && !same_secret(bearer, token) && !same_secret(given, token)) {
      answer(401, "text/plain", "a token is needed: ?token=... or Authorization: Bearer ...\n",
             true, "WWW-Authenticate: Bearer realm=\"headloc\"\r\n");
      return std::nullopt;
    }
    return "?token=" + token;
  }

  // A POST: the write token before anything of the body is read (an unauthenticated client
  // never gets a body buffered), the body, then the handler's answer (404 without one).
  void serve_post(HttpRequest& handled) {
    if (!handled.write_token) {
      answer(401, "text/plain",
             "writing needs the write token: Authorization: Bearer <the token printed at start>\n",
             true, "WWW-Authenticate: Bearer realm=\"headloc-write\"\r\n");
      return;
    }
    BodyRead r = server.read_body(client, request, head_end + 4,
                                  [&](const std::string& interim) { return out.send(interim); });
    if (!r.body) {
      if (r.error_status) answer(r.error_status, "text/plain", r.error_text, true);
      return;
    }
    handled.body = std::move(*r.body);
    const std::optional<HttpAnswer> handler_answer = server.call_handler(handled);
    if (!handler_answer) {
      answer(404, "text/plain", "not found: " + handled.path + "\n", true);
      return;
    }
    answer(handler_answer->status, handler_answer->content_type, handler_answer->body, true,
           handler_answer->extra_headers);
  }

  // GET or HEAD (body false): the page, the metrics, the view, else the handler, else 404.
  void serve_get(const HttpRequest& handled, const std::string& query_suffix, bool body) {
    const std::string& path = handled.path;
    if (path == "/" || path == "/index.html") {
      answer(200, "text/html; charset=utf-8", page(query_suffix), body);
    } else if (path == "/metrics") {
      answer(200, "application/json", server.metrics_body(), body);
    } else if (path == "/snapshot.jpg" || path == "/stream.mjpg") {
      if (!server.view_) {
        answer(503, "text/plain", "no live view\n", true);
        return;
      }
      const Viewer viewer(*server.view_);
      if (path == "/snapshot.jpg") {
        serve_snapshot(body);
      } else {
        serve_stream(body);
      }
    } else if (std::optional<HttpAnswer> handler_answer =
                   server.content_.handle ? server.call_handler(handled) : std::nullopt) {
      answer(handler_answer->status, handler_answer->content_type, handler_answer->body, body,
             handler_answer->extra_headers);
    } else {
      answer(404, "text/plain", "not found: " + path + "\n", body);
    }
  }

  // The HTML page with the current state and the token carried into its links.
  std::string page(const std::string& query_suffix) const {
    std::string page = kPage;
    const std::string state = server.content_.state ? server.content_.state() : "FAULT";
    page.replace(page.find("@STATE@"), 7, state);
    for (std::size_t at; (at = page.find("@QUERY@")) != std::string::npos;)
      page.replace(at, 7, query_suffix);
    return page;
  }

  // The next rendered frame, or the last one if none comes within snapshot_wait_ms (503 if there
  // never was one).
  void serve_snapshot(bool body) {
    LiveView& view = *server.view_;
    const LiveJpeg last = view.latest_jpeg();
    LiveJpeg j =
        view.wait_jpeg(last.sequence, std::chrono::milliseconds(server.options_.snapshot_wait_ms));
    if (!j.bytes) j = last;
    if (!j.bytes) {
      answer(503, "text/plain", "no frame yet\n", true);
      return;
    }
    ++server.requests_;
    if (out.send(head(200, "image/jpeg", j.bytes->size())) && body)
      out.send(j.bytes->data(), j.bytes->size());
  }

  // One JPEG part per rendered frame until the client goes, stalls or the server stops; a frame
  // goes out only when the socket has taken the previous ones (a slow client gets fewer frames).
  void serve_stream(bool body) {
    LiveView& view = *server.view_;
    ++server.requests_;
    if (!out.send(head(200, std::string("multipart/x-mixed-replace; boundary=") + kBoundary,
                       std::string::npos)) ||
        !body)
      return;
    std::uint64_t seen = 0;
    while (!server.stop_) {
      const LiveJpeg j = view.wait_jpeg(seen, std::chrono::milliseconds(100));
      if (out.stalled()) return;  // took nothing for send_timeout_ms
      if (!j.bytes) continue;
      seen = j.sequence;
      if (out.queued() >= kMaxQueuedBytes) continue;  // still behind: skip this frame
      const std::string part =
          std::string("--") + kBoundary +
          "\r\nContent-Type: image/jpeg\r\nContent-Length: " + std::to_string(j.bytes->size()) +
          "\r\n\r\n";
      if (!out.send(part) || !out.send(j.bytes->data(), j.bytes->size()) || !out.send("\r\n"))
        return;  // gone, or too slow
    }
  }
};

void ViewServer::serve(Client& client) {
  Exchange ex{*this, client, Sender(client.fd, options_.send_timeout_ms, stop_), {}};
  if (!ex.read_head()) return;
  int expected = kHead;
  if (!client.phase.compare_exchange_strong(expected, kServing)) return;  // evicted meanwhile
  if (ex.head_end > options_.max_request_bytes) {
    ex.answer(431, "text/plain", "request too large\n", true);
    return;
  }
  const std::optional<RequestLine> line = parse_request_line(ex.request);
  if (!line) {
    ex.answer(400, "text/plain", "malformed request line\n", true);
    return;
  }
  if (!ex.method_allowed(line->method)) return;
  const std::string bearer = bearer_of(ex.request.substr(0, ex.head_end + 2));
  const bool write_token =
      !options_.write_token.empty() && same_secret(bearer, options_.write_token);
  const std::optional<std::string> query_suffix = ex.authorise(line->query, bearer, write_token);
  if (!query_suffix) return;
  HttpRequest handled{line->method, line->path, line->query, "", address_text(client.address),
                      write_token};
  if (line->method == "POST") {
    ex.serve_post(handled);
  } else {
    ex.serve_get(handled, *query_suffix, line->method != "HEAD");
  }
}

// A handler's exception must not end the client's thread (std::terminate): it is a 500.
std::optional<HttpAnswer> ViewServer::call_handler(const HttpRequest& request) const {
  try {
    return content_.handle(request);
  } catch (const std::exception& e) {
    return HttpAnswer{500, "text/plain", std::string("internal error: ") + e.what() + "\n", ""};
  } catch (...) {
    return HttpAnswer{500, "text/plain", "internal error\n", ""};
  }
}

ViewServer::BodyRead ViewServer::read_body(
    const Client& client, const std::string& request, std::size_t head_end,
    const std::function<bool(const std::string&)>& send_interim) {
  const std::string head_text = request.substr(0, head_end - 2);
  auto refused = [](int status, std::string text) {
    return BodyRead{std::nullopt, status, std::move(text) + "\n"};
  };
  int lengths = 0, encodings = 0, types = 0, expects = 0;
  const std::string length_text = header_value(head_text, "Content-Length", &lengths);
  header_value(head_text, "Transfer-Encoding", &encodings);
  const std::string type = header_value(head_text, "Content-Type", &types);
  const std::string expect = header_value(head_text, "Expect", &expects);
  if (encodings > 0)
    return refused(400, "Transfer-Encoding is not accepted; send the body with a Content-Length");
  if (lengths == 0) return refused(411, "a POST needs a Content-Length");
  if (lengths > 1) return refused(400, "more than one Content-Length");
  // Decimal digits only (no sign, no blanks, no list), at most 9 of them: no overflow.
  if (length_text.empty() || length_text.size() > 9 ||
      length_text.find_first_not_of("0123456789") != std::string::npos)
    return refused(
        400, "Content-Length '" + length_text.substr(0, 32) + "' is not a decimal number of bytes");
  const std::size_t length = std::stoul(length_text);
  if (length > options_.max_body_bytes)
    return refused(413, "the body is " + length_text + " bytes; at most " +
                            std::to_string(options_.max_body_bytes));
  const std::string media = type.substr(0, type.find(';'));
  if (types != 1 || !same_text_nocase(media, "application/json"))
    return refused(415, "the body must be Content-Type: application/json");
  if (expects > 1 || (expects == 1 && !same_text_nocase(expect, "100-continue")))
    return refused(417, "only Expect: 100-continue is understood");
  std::string body = request.substr(std::min(head_end, request.size()));
  if (expects == 1 && body.size() < length && !send_interim("HTTP/1.1 100 Continue\r\n\r\n"))
    return {};
  // The body within the same deadline as the head, from the connect: a client dripping its body
  // keeps its thread no longer than a slow head would.
  const std::int64_t deadline = client.since_ns + ms_to_ns(options_.request_timeout_ms);
  char buf[4096];
  while (body.size() < length) {
    const std::int64_t left_ms = (deadline - steady_now_ns()) / 1000000;
    if (stop_) return {};
    if (left_ms <= 0) return refused(408, "the body did not arrive in time");
    pollfd p{client.fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<std::int64_t>(left_ms, 200)));
    if (ready < 0 && errno != EINTR) return {};
    if (ready <= 0) continue;
    const ssize_t k = ::recv(client.fd, buf, std::min(sizeof(buf), length - body.size()), 0);
    if (k < 0 && (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK)) continue;
    if (k <= 0) return {};  // the client went away before its body was complete
    body.append(buf, static_cast<std::size_t>(k));
  }
  body.resize(length);  // bytes after the body (a second request) are not served
  return {std::move(body), 0, ""};
}

}  // namespace headloc
