#include "headloc/monitor/view_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <string_view>
#include <thread>

#include "headloc/core/error.h"
#include "headloc/monitor/live_view.h"

namespace headloc {

namespace {

using Clock = std::chrono::steady_clock;

constexpr const char* kBoundary = "headlocframe";

const char* kPage = R"(<!doctype html>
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
<img src="/stream.mjpg" alt="live view">
<script>
const colours = {CLEAR: '#0a0', WARNING: '#ec0', SLOW: '#f80', STOP: '#d00', FAULT: '#d00'};
const state = document.getElementById('state');
state.style.background = colours[state.textContent] || '#d00';
async function tick() {
  try {
    const m = await (await fetch('/metrics', {cache: 'no-store'})).json();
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

// Writes everything or fails (peer gone, or one send blocked past SO_SNDTIMEO).
bool send_all(int fd, const void* data, std::size_t n) {
  const auto* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t k = ::send(fd, p, n, MSG_NOSIGNAL);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return false;
    p += k;
    n -= static_cast<std::size_t>(k);
  }
  return true;
}
bool send_all(int fd, std::string_view s) { return send_all(fd, s.data(), s.size()); }

const char* reason_phrase(int status) {
  switch (status) {
    case 200:
      return "OK";
    case 400:
      return "Bad Request";
    case 404:
      return "Not Found";
    case 405:
      return "Method Not Allowed";
    case 408:
      return "Request Timeout";
    case 431:
      return "Request Header Fields Too Large";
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

bool valid_token(std::string_view t) {
  if (t.empty()) return false;
  for (const char c : t)
    if (c < 'A' || c > 'Z') return false;
  return true;
}

}  // namespace

void ViewServerOptions::validate() const {
  in_addr a{};
  require_option(ipv4(bind_address, &a), "--view-bind", "'" + bind_address + "'",
                 "an IPv4 address such as 127.0.0.1");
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
}

ViewServer::ViewServer(ViewServerOptions options, LiveView* view, ViewServerContent content)
    : options_(std::move(options)), view_(view), content_(std::move(content)) {
  options_.validate();
  const std::string where = options_.bind_address + ":" + std::to_string(options_.port);
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (listen_fd_ < 0)
    throw Error("view server: socket() failed: " + std::string(std::strerror(errno)));
  const int yes = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(options_.port));
  ipv4(options_.bind_address, &addr.sin_addr);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::listen(listen_fd_, 16) != 0) {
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
    if (all && !c.done) ::shutdown(c.fd, SHUT_RDWR);  // wakes a blocked recv/send
    if (all || c.done) {
      c.thread.join();
      ::close(c.fd);
      it = client_list_.erase(it);
    } else {
      ++it;
    }
  }
}

void ViewServer::accept_loop() {
  while (!stop_) {
    pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_pipe_[0], POLLIN, 0}};
    const int ready = ::poll(fds, 2, 500);
    reap(false);
    if (ready <= 0 || stop_ || (fds[1].revents & POLLIN)) continue;
    if (!(fds[0].revents & POLLIN)) continue;
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (fd < 0) {
      // Out of descriptors (EMFILE, ENFILE) or memory: the pending connection stays queued and
      // poll reports it again at once; wait a little instead of spinning.
      if (errno != EINTR && errno != EAGAIN && errno != ECONNABORTED)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    timeval tv{options_.send_timeout_ms / 1000, (options_.send_timeout_ms % 1000) * 1000};
    ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
    if (clients_ >= options_.max_clients) {
      // Best effort: the answer fits the socket buffer, so this does not wait.
      const std::string body = "too many clients\n";
      send_all(fd, head(503, "text/plain", body.size()) + body);
      ++requests_;
      ++rejected_;
      ::close(fd);
      continue;
    }
    auto client = std::make_unique<Client>();
    client->fd = fd;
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
}

void ViewServer::serve(Client& client) {
  const int fd = client.fd;
  auto answer = [&](int status, const std::string& type, const std::string& body, bool with_body,
                    const std::string& extra = "") {
    ++requests_;
    if (status >= 400) ++rejected_;
    send_all(fd, head(status, type, body.size(), extra) + (with_body ? body : ""));
  };
  // Read the request line and headers (bounded in size and time).
  std::string request;
  const auto deadline = Clock::now() + std::chrono::milliseconds(options_.request_timeout_ms);
  std::size_t end = std::string::npos;
  char buf[2048];
  while (end == std::string::npos) {
    if (request.size() > options_.max_request_bytes) {
      answer(431, "text/plain", "request too large\n", true);
      return;
    }
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0 || stop_) {
      if (!stop_) answer(408, "text/plain", "request timeout\n", true);
      return;
    }
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 200)));
    if (ready < 0 && errno != EINTR) return;
    if (ready <= 0) continue;
    const ssize_t k = ::recv(fd, buf, sizeof(buf), 0);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return;  // the client went away
    request.append(buf, static_cast<std::size_t>(k));
    end = request.find("\r\n\r\n");
  }
  if (end > options_.max_request_bytes) {
    answer(431, "text/plain", "request too large\n", true);
    return;
  }
  // Request line: METHOD SP TARGET SP HTTP/1.x
  const std::string line = request.substr(0, request.find("\r\n"));
  const std::size_t a = line.find(' ');
  const std::size_t b = a == std::string::npos ? a : line.find(' ', a + 1);
  const std::string method = line.substr(0, a);
  const std::string target = a == std::string::npos ? "" : line.substr(a + 1, b - a - 1);
  const std::string version = b == std::string::npos ? "" : line.substr(b + 1);
  if (!valid_token(method) || target.empty() || target[0] != '/' ||
      target.find_first_of(" \t") != std::string::npos ||
      (version != "HTTP/1.1" && version != "HTTP/1.0")) {
    answer(400, "text/plain", "malformed request line\n", true);
    return;
  }
  const bool body = method != "HEAD";
  if (method != "GET" && method != "HEAD") {
    answer(405, "text/plain", "only GET and HEAD\n", true, "Allow: GET, HEAD\r\n");
    return;
  }
  const std::string path = target.substr(0, target.find('?'));
  if (path == "/" || path == "/index.html") {
    std::string page = kPage;
    const std::string state = content_.state ? content_.state() : "FAULT";
    page.replace(page.find("@STATE@"), 7, state);
    answer(200, "text/html; charset=utf-8", page, body);
  } else if (path == "/metrics") {
    answer(200, "application/json", content_.metrics_json ? content_.metrics_json() : "{}", body);
  } else if (path == "/snapshot.jpg" || path == "/stream.mjpg") {
    if (!view_) {
      answer(503, "text/plain", "no live view\n", true);
      return;
    }
    struct Viewer {  // frames are rendered while a viewer is registered
      LiveView& v;
      explicit Viewer(LiveView& view) : v(view) { v.add_viewer(); }
      ~Viewer() { v.remove_viewer(); }
    } viewer(*view_);
    if (path == "/snapshot.jpg") {
      const LiveJpeg last = view_->latest_jpeg();
      LiveJpeg j =
          view_->wait_jpeg(last.sequence, std::chrono::milliseconds(options_.snapshot_wait_ms));
      if (!j.bytes) j = last;
      if (!j.bytes) {
        answer(503, "text/plain", "no frame yet\n", true);
        return;
      }
      ++requests_;
      if (send_all(fd, head(200, "image/jpeg", j.bytes->size())) && body)
        send_all(fd, j.bytes->data(), j.bytes->size());
      return;
    }
    ++requests_;
    if (!send_all(fd, head(200, std::string("multipart/x-mixed-replace; boundary=") + kBoundary,
                           std::string::npos)) ||
        !body)
      return;
    std::uint64_t seen = 0;
    while (!stop_) {
      const LiveJpeg j = view_->wait_jpeg(seen, std::chrono::milliseconds(250));
      if (!j.bytes) continue;
      seen = j.sequence;
      const std::string part =
          std::string("--") + kBoundary +
          "\r\nContent-Type: image/jpeg\r\nContent-Length: " + std::to_string(j.bytes->size()) +
          "\r\n\r\n";
      if (!send_all(fd, part) || !send_all(fd, j.bytes->data(), j.bytes->size()) ||
          !send_all(fd, "\r\n"))
        return;  // gone, or too slow
    }
  } else {
    answer(404, "text/plain", "not found: " + path + "\n", body);
  }
}

}  // namespace headloc
