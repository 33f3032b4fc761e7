// A small HTTP/1.1 server on POSIX sockets for the live view and the metrics, on loopback by
// default (a non-loopback address needs allow_remote and a token).
//
//   GET /              a small HTML page: the stream and the current state (refreshed from
//                      /metrics every second)
//   GET /stream.mjpg   multipart/x-mixed-replace; boundary=headlocframe: one JPEG part per
//                      rendered frame; a client always gets the newest frame and skips the rest
//   GET /snapshot.jpg  the next rendered frame (or the last one if none comes within
//                      snapshot_wait_ms; 503 if there never was one)
//   GET /metrics       the metrics JSON (metrics.h), computed at most every metrics_cache_ms
//   other GET paths    ViewServerContent::handle when set (the setup page), else 404
//   POST               only with ViewServerContent::handle and a write_token (else 405): the
//                      write token is checked first (401), then the body's framing: a
//                      Content-Length is required (411; Transfer-Encoding is refused, 400), a
//                      malformed or repeated one is 400, one over max_body_bytes 413, a
//                      Content-Type other than application/json 415; "Expect: 100-continue" gets
//                      100 Continue (any other Expect 417); the body must arrive within the
//                      same request_timeout_ms of the connect as the head (408). Then handle.
//   anything else      404; HEAD is answered like GET without the body; other methods 405; a
//                      malformed request line 400; a request (line + headers) over
//                      max_request_bytes 431; a request head not complete within
//                      request_timeout_ms of the connect 408; a wrong or missing token 401.
//
// Defences (docs/safety.md): no client can make the processing thread wait or starve the others.
//  - Per client address, a token bucket (rate_per_s, rate_burst) counts connections; beyond it a
//    connection gets 429 with Retry-After from the accept thread, without a thread or any work.
//  - At most max_clients connections have a thread. When all are taken, the oldest connection
//    that has not yet sent its whole request head (a slowloris) is dropped for the new one; when
//    every slot serves a request, the new one gets 503 with Retry-After. Refusals end with a
//    lingering close (the answer, FIN, then the rest of the request read and discarded), so that
//    the client reads the answer instead of a reset.
//  - A client that takes no data for send_timeout_ms is dropped (measured on the socket's queue,
//    SIOCOUTQ, not per send() call); a stream sends a new frame only when the previous one has
//    left the socket, so a slow client gets fewer frames, never an ever longer queue.
//  - /metrics is served from a cache: a flood costs the metrics lock at most one snapshot per
//    metrics_cache_ms.
// One request per connection (Connection: close). The processing thread never waits for the
// server (LiveView decouples them).
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

namespace headloc {

class LiveView;

// True for an IPv4 address in 127.0.0.0/8.
bool is_loopback_address(const std::string& ipv4);

struct ViewServerOptions {
  std::string bind_address = "127.0.0.1";  // IPv4 address to listen on ("0.0.0.0" = all)
  int port = 8080;                         // TCP port, 1 to 65535; 0 = any free port
  bool allow_remote = false;               // a non-loopback bind_address is refused without it
  std::string token;  // when set, every request needs ?token=T or "Authorization: Bearer T"
                      // (else 401); required off loopback; 16 to 256 of [A-Za-z0-9._~-]
  // When set, POST is possible (with ViewServerContent::handle): every POST needs
  // "Authorization: Bearer W" (never in the URL: a URL ends up in histories and logs), else 401;
  // a request carrying it also passes the token check above. 16 to 256 of [A-Za-z0-9._~-].
  std::string write_token;
  std::size_t max_body_bytes = 65536;    // a POST's body, bytes, [0, 16 MiB]
  int max_clients = 16;                  // connections with a thread, [1, 256]
  std::size_t max_request_bytes = 8192;  // request line + headers, bytes, [256, 1 MiB]
  int request_timeout_ms = 3000;         // request head complete after the connect, [10, 600000]
  int send_timeout_ms = 5000;   // a client that takes no data this long is dropped, [10, 600000]
  int snapshot_wait_ms = 2000;  // /snapshot.jpg waits this long for a frame, ms, >= 0
  double rate_per_s = 10;       // connections per second per client address, [0.01, 100000]
  int rate_burst = 40;          // ... and at once (the bucket's size), [1, 1000000]
  int metrics_cache_ms = 200;   // /metrics JSON recomputed at most this often, [0, 10000]
  // Throws OptionError naming the option (--view-bind, --view-token, ...).
  void validate() const;
};

// A request passed to ViewServerContent::handle (its head checked, its body complete).
struct HttpRequest {
  std::string method;        // GET, HEAD or POST
  std::string path;          // the target before '?', e.g. /setup/zones
  std::string query;         // after '?', without it ("" if none)
  std::string body;          // POST only: exactly Content-Length bytes
  std::string peer;          // the client's address, dotted IPv4
  bool write_token = false;  // it carried the write token (always true for a POST)
};
// Its answer. HEAD gets the same without the body.
struct HttpAnswer {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::string extra_headers;  // "Name: value\r\n" lines (a Location, say)
};

// What the server shows besides the view: called from client threads (must be thread-safe).
struct ViewServerContent {
  std::function<std::string()> metrics_json;  // the /metrics body
  std::function<std::string()> state;         // "CLEAR", ... for the page's first paint
  // Every request the server does not serve itself (any POST, a GET or HEAD of another path):
  // the answer, or nullopt for 404. Called on the client's thread, which it may keep for a while
  // (a file write) but never for long: the server's thread count is bounded. An exception it
  // throws is answered 500.
  std::function<std::optional<HttpAnswer>(const HttpRequest&)> handle;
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
  std::uint64_t requests() const { return requests_; }          // answered (any status)
  std::uint64_t rejected() const { return rejected_; }          // 4xx/5xx answers
  std::uint64_t rate_limited() const { return rate_limited_; }  // 429 answers
  std::uint64_t evicted() const { return evicted_; }  // dropped for an unfinished request head
  int clients() const { return clients_; }            // connections with a thread now
  // Stops accepting, closes every connection and joins every thread. Idempotent.
  void stop();

 private:
  enum Phase : int { kHead, kServing, kEvicted };
  struct Client {
    int fd = -1;
    std::uint32_t address = 0;  // the client's IPv4 address, host order
    std::int64_t since_ns = 0;
    std::thread thread;
    std::atomic<int> phase{kHead};
    std::atomic<bool> done{false};
  };
  struct Lingering {
    int fd;
    std::int64_t until_ns;
  };
  struct Bucket {
    double tokens;
    std::int64_t at_ns;
  };
  void accept_loop();
  void admit(int fd, std::uint32_t address);
  bool take_token(std::uint32_t address, std::int64_t now_ns);
  bool evict_oldest_head();
  void refuse(int fd, int status, const std::string& extra, const std::string& body);
  void linger_service(const std::vector<short>& revents, std::int64_t now_ns);
  void serve(Client& client);
  struct Exchange;  // one request and its answer, the steps of serve() (view_server.cc)
  // A POST's framing and body (request holds the head and what came after it): the body, or
  // nullopt when the client was answered with an error (error_status, error_text) or went away.
  struct BodyRead {
    std::optional<std::string> body;
    int error_status = 0;  // 0: the client went away or the server stops (no answer)
    std::string error_text;
  };
  std::optional<HttpAnswer> call_handler(const HttpRequest& request) const;
  // send_interim sends "100 Continue" (false: the client is gone).
  BodyRead read_body(const Client& client, const std::string& request, std::size_t head_end,
                     const std::function<bool(const std::string&)>& send_interim);
  std::string metrics_body();
  void reap(bool all);

  ViewServerOptions options_;
  LiveView* view_;
  ViewServerContent content_;
  int listen_fd_ = -1;
  int wake_pipe_[2] = {-1, -1};
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> requests_{0}, rejected_{0}, rate_limited_{0}, evicted_{0};
  std::atomic<int> clients_{0};
  std::mutex clients_mutex_;
  std::list<std::unique_ptr<Client>> client_list_;
  std::vector<Lingering> lingering_;                   // accept thread only
  std::unordered_map<std::uint32_t, Bucket> buckets_;  // accept thread only
  std::mutex metrics_mutex_;
  std::string metrics_cache_;
  std::int64_t metrics_at_ns_ = 0;
  bool metrics_valid_ = false;
  std::thread accept_thread_;
};

}  // namespace headloc
