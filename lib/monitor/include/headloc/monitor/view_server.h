// A minimal HTTP/1.1 server on POSIX sockets for the live view and the metrics, on loopback by
// default (every listener binds to 127.0.0.1 unless told otherwise).
//
//   GET /              a small HTML page: the stream and the current state (refreshed from
//                      /metrics every second)
//   GET /stream.mjpg   multipart/x-mixed-replace; boundary=headlocframe: one JPEG part per
//                      rendered frame; a client always gets the newest frame and skips the rest
//   GET /snapshot.jpg  the next rendered frame (or the last one if none comes within
//                      snapshot_wait_ms; 503 if there never was one)
//   GET /metrics       the metrics JSON (metrics.h)
//   anything else      404; HEAD is answered like GET without the body; other methods 405; a
//                      malformed request line 400; a request (line + headers) over
//                      max_request_bytes 431; a request not complete within request_timeout_ms 408;
//                      connections beyond max_clients 503.
// One request per connection (Connection: close). Each client has its own thread, so a slow
// client blocks only itself; a write that takes longer than send_timeout_ms drops the client.
// The processing thread never waits for the server (LiveView decouples them).
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

namespace headloc {

class LiveView;

struct ViewServerOptions {
  std::string bind_address = "127.0.0.1";  // IPv4 address to listen on ("0.0.0.0" = all)
  int port = 8080;                         // TCP port, 1 to 65535; 0 = any free port
  int max_clients = 16;                    // simultaneous connections, [1, 256]
  std::size_t max_request_bytes = 8192;    // request line + headers, bytes, [256, 1 MiB]
  int request_timeout_ms = 5000;           // to receive the whole request, ms, [10, 600000]
  int send_timeout_ms = 5000;              // one write to a client, ms, [10, 600000]
  int snapshot_wait_ms = 2000;             // /snapshot.jpg waits this long for a frame, ms, >= 0
  void validate() const;
};

// What the server shows besides the view: both called from client threads (must be thread-safe).
struct ViewServerContent {
  std::function<std::string()> metrics_json;  // the /metrics body
  std::function<std::string()> state;         // "CLEAR", ... for the page's first paint
};

class ViewServer {
 public:
  // Binds and starts serving. view may be null (then /stream.mjpg and /snapshot.jpg answer 503).
  // Throws Error naming the address and port if it cannot listen.
  ViewServer(ViewServerOptions options, LiveView* view, ViewServerContent content);
  ~ViewServer();  // stop()
  ViewServer(const ViewServer&) = delete;
  ViewServer& operator=(const ViewServer&) = delete;

  int port() const { return port_; }
  std::uint64_t requests() const { return requests_; }  // requests answered (any status)
  std::uint64_t rejected() const { return rejected_; }  // 4xx/5xx answers
  int clients() const { return clients_; }              // connections open now
  // Stops accepting, closes every connection and joins every thread. Idempotent.
  void stop();

 private:
  struct Client {
    int fd = -1;
    std::thread thread;
    std::atomic<bool> done{false};
  };
  void accept_loop();
  void serve(Client& client);
  void reap(bool all);

  ViewServerOptions options_;
  LiveView* view_;
  ViewServerContent content_;
  int listen_fd_ = -1;
  int wake_pipe_[2] = {-1, -1};
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> requests_{0}, rejected_{0};
  std::atomic<int> clients_{0};
  std::mutex clients_mutex_;
  std::list<std::unique_ptr<Client>> client_list_;
  std::thread accept_thread_;
};

}  // namespace headloc
