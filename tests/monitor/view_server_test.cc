// The live view's HTTP server with a real client over 127.0.0.1 (plain sockets): the page, the
// snapshot (a decodable JPEG of the frame's size), the MJPEG stream (several parts), the metrics
// JSON, 404 / 400 / 405 / 431 / 503, a client that never reads, and a clean stop with clients
// connected. Then the run loop with the server: /metrics during a run and a requested metrics
// event (what SIGUSR1 does in the program).
#include "headloc/monitor/view_server.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/live_view.h"
#include "headloc/monitor/runner.h"
#include "noise_source.h"
#include "test_cell.h"
#include "test_servers.h"

namespace headloc {
namespace {

using testing_cell::one_zone_config;
using testing_cell::test_rig;
using testing_sources::NoiseSource;

using namespace std::chrono_literals;
using nlohmann::json;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "text: " << (text).substr(0, 400)

using testing_servers::read_all;
int connect_to(int port) { return testing_servers::connect_loopback(port); }
std::string request(int port, const std::string& raw) {
  return testing_servers::http_request(port, raw);
}
std::string get(int port, const std::string& path) {
  return request(port, "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n");
}
std::string body_of(const std::string& answer) {
  const std::size_t at = answer.find("\r\n\r\n");
  return at == std::string::npos ? "" : answer.substr(at + 4);
}

LiveViewGeometry geometry() {
  LiveViewGeometry g;
  g.K = cv::Matx33d(60, 0, 32, 0, 60, 24, 0, 0, 1);
  g.floor = cv::Vec4d(0, -1, 0, 1.5);
  g.hazard_left = cv::Vec3d(0, 0.5, 4.0);
  g.zones = {{"danger", ZoneKind::kStop, 1.0}};
  return g;
}

// Feeds the view a frame every 5 ms on its own thread, like the run loop (only while watched).
class Feeder {
 public:
  explicit Feeder(LiveView& view, cv::Size size = {160, 120}) {
    thread_ = std::thread([this, &view, size] {
      cv::Mat image(size, CV_8UC3, cv::Scalar(90, 90, 90));
      MonitorStep s;
      s.state = SafetyState::kSlow;
      while (!stop_) {
        s.frame = std::to_string(++frames_);
        view.submit(s, image, true, 1.0);
        std::this_thread::sleep_for(5ms);
      }
    });
  }
  ~Feeder() {
    stop_ = true;
    thread_.join();
  }
  std::uint64_t frames() const { return frames_; }

 private:
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> frames_{0};
  std::thread thread_;
};

ViewServerOptions loopback() {
  ViewServerOptions o;
  o.port = 0;
  o.request_timeout_ms = 500;
  o.snapshot_wait_ms = 2000;
  return o;
}

ViewServerContent content() {
  ViewServerContent c;
  c.metrics_json = [] {
    MetricsSnapshot m;
    m.state = SafetyState::kSlow;
    m.frames = 12;
    return metrics_json(m);
  };
  c.state = [] { return std::string("SLOW"); };
  return c;
}

TEST(ViewServer, ServesThePageSnapshotStreamAndMetrics) {
  LiveView view(geometry());
  ViewServer server(loopback(), &view, content());
  ASSERT_GT(server.port(), 0);
  Feeder feeder(view);

  const std::string page = get(server.port(), "/");
  EXPECT_CONTAINS(page, "HTTP/1.1 200 OK\r\n");
  EXPECT_CONTAINS(page, "Content-Type: text/html");
  EXPECT_CONTAINS(page, "<img src=\"/stream.mjpg\"");
  EXPECT_CONTAINS(page, ">SLOW</div>");

  const std::string snap = get(server.port(), "/snapshot.jpg");
  EXPECT_CONTAINS(snap, "HTTP/1.1 200 OK\r\n");
  EXPECT_CONTAINS(snap, "Content-Type: image/jpeg");
  const std::string jpeg = body_of(snap);
  EXPECT_CONTAINS(snap, "Content-Length: " + std::to_string(jpeg.size()) + "\r\n");
  const cv::Mat decoded =
      cv::imdecode(std::vector<uchar>(jpeg.begin(), jpeg.end()), cv::IMREAD_COLOR);
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(decoded.size(), cv::Size(160, 120));

  // The stream: read three parts, each a JPEG of the right size.
  const int fd = connect_to(server.port());
  const std::string req = "GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n";
  ::send(fd, req.data(), req.size(), MSG_NOSIGNAL);
  const std::string stream = read_all(fd, "--headlocframe\r\n", 4);
  ::close(fd);
  EXPECT_CONTAINS(stream, "Content-Type: multipart/x-mixed-replace; boundary=headlocframe");
  std::size_t parts = 0;
  for (std::size_t at = stream.find("--headlocframe\r\n"); at != std::string::npos;
       at = stream.find("--headlocframe\r\n", at + 1)) {
    const std::size_t len_at = stream.find("Content-Length: ", at);
    const std::size_t data_at = stream.find("\r\n\r\n", at);
    ASSERT_NE(len_at, std::string::npos);
    const std::size_t len = std::stoul(stream.substr(len_at + 16));
    if (data_at + 4 + len > stream.size()) break;  // the last part may be cut off
    const std::string part = stream.substr(data_at + 4, len);
    const cv::Mat img =
        cv::imdecode(std::vector<uchar>(part.begin(), part.end()), cv::IMREAD_COLOR);
    ASSERT_EQ(img.size(), cv::Size(160, 120)) << "part " << parts;
    ++parts;
  }
  EXPECT_GE(parts, 2u);

  const std::string metrics = get(server.port(), "/metrics");
  EXPECT_CONTAINS(metrics, "Content-Type: application/json");
  const json m = json::parse(body_of(metrics));
  EXPECT_EQ(m["state"], "SLOW");
  EXPECT_EQ(m["frames"], 12);
  EXPECT_TRUE(m["latency_ms"].is_object());
  EXPECT_TRUE(m["drops"].contains("mailbox"));

  // HEAD: headers only.
  const std::string head = request(server.port(), "HEAD /metrics HTTP/1.1\r\n\r\n");
  EXPECT_CONTAINS(head, "HTTP/1.1 200 OK\r\n");
  EXPECT_EQ(body_of(head), "");
}

TEST(ViewServer, BadRequestsGetTheirStatus) {
  LiveView view(geometry());
  ViewServer server(loopback(), &view, content());
  const int port = server.port();
  EXPECT_CONTAINS(get(port, "/nothing-here"), "HTTP/1.1 404 Not Found\r\n");
  EXPECT_CONTAINS(get(port, "/stream.mjpg/../etc"), "HTTP/1.1 404 Not Found\r\n");
  EXPECT_CONTAINS(request(port, "GARBAGE\r\n\r\n"), "HTTP/1.1 400 Bad Request\r\n");
  EXPECT_CONTAINS(request(port, "GET index.html HTTP/1.1\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  EXPECT_CONTAINS(request(port, "GET / HTTP/9\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  EXPECT_CONTAINS(request(port, "get / HTTP/1.1\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  EXPECT_CONTAINS(request(port, "POST /metrics HTTP/1.1\r\nContent-Length: 0\r\n\r\n"),
                  "HTTP/1.1 405 Method Not Allowed\r\n");
  // A header block over the limit, with or without its end.
  const std::string big(20000, 'a');
  EXPECT_CONTAINS(request(port, "GET / HTTP/1.1\r\nX-Big: " + big + "\r\n\r\n"),
                  "HTTP/1.1 431 Request Header Fields Too Large\r\n");
  EXPECT_CONTAINS(request(port, "GET / HTTP/1.1\r\nX-Big: " + big),
                  "HTTP/1.1 431 Request Header Fields Too Large\r\n");
  // An incomplete request times out.
  EXPECT_CONTAINS(request(port, "GET / HTTP/1.1\r\n"), "HTTP/1.1 408 Request Timeout\r\n");
  // No frame ever: the snapshot says so after its wait.
  ViewServerOptions o = loopback();
  o.snapshot_wait_ms = 50;
  ViewServer quick(o, &view, content());
  EXPECT_CONTAINS(get(quick.port(), "/snapshot.jpg"), "HTTP/1.1 503 Service Unavailable\r\n");
  EXPECT_GE(server.rejected(), 9u);
}

TEST(ViewServer, ClientsBeyondTheLimitGet503AndABusyPortIsNamed) {
  LiveView view(geometry());
  ViewServerOptions o = loopback();
  o.max_clients = 2;
  o.request_timeout_ms = 5000;
  ViewServer server(o, &view, content());
  // Two stream viewers hold both slots (idle connections would not: a connection that has not
  // sent its request yet gives its slot to a new one, see AttackHttp.Slowloris*).
  const int a = connect_to(server.port()), b = connect_to(server.port());
  const std::string stream = "GET /stream.mjpg HTTP/1.1\r\n\r\n";
  ::send(a, stream.data(), stream.size(), MSG_NOSIGNAL);
  ::send(b, stream.data(), stream.size(), MSG_NOSIGNAL);
  for (int i = 0; i < 2000 && server.requests() < 2; ++i) std::this_thread::sleep_for(5ms);
  ASSERT_EQ(server.clients(), 2);
  const std::string refused = get(server.port(), "/");
  EXPECT_CONTAINS(refused, "HTTP/1.1 503 Service Unavailable\r\n");
  EXPECT_CONTAINS(refused, "Retry-After: ");
  ::close(a);
  ::close(b);
  ViewServerOptions same = loopback();
  same.port = server.port();
  try {
    ViewServer clash(same, &view, content());
    ADD_FAILURE() << "a second server on the same port";
  } catch (const Error& e) {
    EXPECT_CONTAINS(std::string(e.what()),
                    "view server: cannot listen on 127.0.0.1:" + std::to_string(server.port()));
  }
  same.bind_address = "localhost";
  EXPECT_THROW(same.validate(), Error);
}

TEST(ViewServer, AClientThatNeverReadsBlocksNobodyAndStopIsClean) {
  LiveView view(geometry());
  ViewServerOptions o = loopback();
  o.send_timeout_ms = 200;
  auto server = std::make_unique<ViewServer>(o, &view, content());
  // A stream client with a tiny receive buffer that never reads.
  const int stuck = ::socket(AF_INET, SOCK_STREAM, 0);
  const int small = 1024;
  ::setsockopt(stuck, SOL_SOCKET, SO_RCVBUF, &small, sizeof(small));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<std::uint16_t>(server->port()));
  ASSERT_EQ(::connect(stuck, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  const std::string req = "GET /stream.mjpg HTTP/1.1\r\n\r\n";
  ::send(stuck, req.data(), req.size(), MSG_NOSIGNAL);
  {
    Feeder feeder(view, {640, 480});  // large frames fill the socket at once
    // Another client is served meanwhile, and the producer never waits.
    for (int i = 0; i < 3; ++i) {
      const std::string snap = get(server->port(), "/snapshot.jpg");
      EXPECT_CONTAINS(snap, "HTTP/1.1 200 OK\r\n");
    }
    const std::uint64_t before = feeder.frames();
    for (int i = 0; i < 400 && feeder.frames() < before + 20; ++i) std::this_thread::sleep_for(5ms);
    EXPECT_GE(feeder.frames(), before + 20);
  }
  // A connected stream client that reads does not keep stop() from returning.
  const int reader = connect_to(server->port());
  ::send(reader, req.data(), req.size(), MSG_NOSIGNAL);
  for (int i = 0; i < 200 && server->clients() < 2; ++i) std::this_thread::sleep_for(5ms);
  server->stop();
  EXPECT_EQ(server->clients(), 0);
  EXPECT_EQ(connect_to(o.port == 0 ? server->port() : o.port), -1) << "nobody listens any more";
  server.reset();
  ::close(stuck);
  ::close(reader);
}

class StagedPerception : public PerceptionPipeline {
 public:
  PerceptionResult process(const StereoFrame& f, const SearchPlan&) override {
    PerceptionResult r;
    r.stage_ms = {{"rectify", 0.5}, {"disparity", 2.0}};
    r.time_ms = 2.5;
    r.left_rectified = f.left;
    r.heads.push_back({{0.2, 0.0, 2.5}, cv::Rect(20, 10, 10, 12), 1.0});
    return r;
  }
  std::string describe() const override { return "staged"; }
};

TEST(ViewServer, TheRunLoopFeedsTheViewAndTheMetrics) {
  MonitorConfig c = one_zone_config();
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  c.faults.min_disparity_coverage = 0;
  Monitor monitor(c, test_rig(), std::nullopt);
  RunMetrics metrics;
  LiveView view(live_view_geometry(monitor));
  ViewServerContent content;
  content.metrics_json = [&metrics] { return metrics_json(metrics.snapshot()); };
  content.state = [&metrics] { return std::string(to_string(metrics.snapshot().state)); };
  ViewServer server(loopback(), &view, content);
  const std::filesystem::path events_file = test::process_temp_dir("headloc_view") / "events";
  EventLog events(events_file);
  MonitorOutputs out;
  out.metrics = &metrics;
  out.view = &view;
  out.events = &events;
  std::atomic<bool> stop{false}, metrics_request{false};
  RunOptions ro;
  ro.stop = &stop;
  ro.metrics_request = &metrics_request;
  ro.metrics_period_s = 1e6;  // only the requested one
  NoiseSource source(100000, 10ms);
  StagedPerception perception;
  json during;
  std::string snapshot;
  std::thread client([&] {
    for (int i = 0; i < 500 && metrics.snapshot().frames < 5; ++i) std::this_thread::sleep_for(5ms);
    during = json::parse(body_of(get(server.port(), "/metrics")));
    snapshot = get(server.port(), "/snapshot.jpg");
    metrics_request = true;  // what SIGUSR1 sets in the program
    for (int i = 0; i < 500 && metrics_request; ++i) std::this_thread::sleep_for(5ms);
    stop = true;
  });
  const RunSummary s = run_monitor(monitor, source, perception, out, ro);
  client.join();
  EXPECT_EQ(s.end_reason, "stopped");
  EXPECT_GE(during["frames"].get<int>(), 5);
  EXPECT_EQ(during["state"], "STOP");  // the head is 0.5 m from the hazard
  EXPECT_GT(during["fps"].get<double>(), 0);
  for (const char* stage : {"capture_to_processing", "rectify", "disparity", "perception",
                            "monitor", "outputs", "processing", "response"})
    EXPECT_TRUE(during["latency_ms"].contains(stage)) << stage << ": " << during.dump();
  EXPECT_DOUBLE_EQ(during["latency_ms"]["disparity"]["median"].get<double>(), 2.0);
  EXPECT_LE(during["latency_ms"]["response"]["median"].get<double>(),
            during["latency_ms"]["response"]["max"].get<double>());
  EXPECT_CONTAINS(snapshot, "HTTP/1.1 200 OK\r\n");
  const std::string jpeg = body_of(snapshot);
  EXPECT_EQ(cv::imdecode(std::vector<uchar>(jpeg.begin(), jpeg.end()), cv::IMREAD_COLOR).size(),
            cv::Size(64, 48));
  EXPECT_GT(view.encoded(), 0u);
  // The requested metrics event, with the snapshot's fields.
  std::ifstream in(events_file);
  bool found = false;
  for (std::string line; std::getline(in, line);) {
    const json e = json::parse(line);
    if (e["event"] != "metrics") continue;
    found = true;
    EXPECT_EQ(e["requested"], true);
    EXPECT_GE(e["frames"].get<int>(), 5);
    EXPECT_TRUE(e["latency_ms"].contains("response"));
    EXPECT_TRUE(e["camera"].contains("losses"));
  }
  EXPECT_TRUE(found);
  std::filesystem::remove(events_file);
}

// ---- POST (the setup page's writes) ---------------------------------------------------------

constexpr const char* kWriteToken = "write-token-0123456789";

// A server with a handler that echoes what it got (and counts the POSTs that reached it).
struct EchoServer {
  std::atomic<int> posts{0};
  std::mutex mutex;
  std::string last_body;
  ViewServer server;
  explicit EchoServer(ViewServerOptions o = loopback())
      : server(
            [&] {
              o.write_token = kWriteToken;
              o.max_body_bytes = 1000;
              return o;
            }(),
            nullptr,
            [this] {
              ViewServerContent c = content();
              c.handle = [this](const HttpRequest& r) -> std::optional<HttpAnswer> {
                if (r.path != "/echo") return std::nullopt;
                if (r.method == "POST") {
                  ++posts;
                  std::lock_guard<std::mutex> lock(mutex);
                  last_body = r.body;
                }
                return HttpAnswer{200, "application/json",
                                  json{{"method", r.method},
                                       {"body", r.body},
                                       {"query", r.query},
                                       {"peer", r.peer},
                                       {"write", r.write_token}}
                                      .dump(),
                                  ""};
              };
              return c;
            }()) {}
  int port() const { return server.port(); }
};

std::string post_raw(int port, const std::string& headers, const std::string& body) {
  return request(port, "POST /echo HTTP/1.1\r\nHost: 127.0.0.1\r\n" + headers + "\r\n" + body);
}
std::string auth() { return std::string("Authorization: Bearer ") + kWriteToken + "\r\n"; }
std::string json_type() { return "Content-Type: application/json\r\n"; }
std::string length(std::size_t n) { return "Content-Length: " + std::to_string(n) + "\r\n"; }

TEST(ViewServerPost, AWellFormedPostReachesTheHandlerWithItsExactBody) {
  EchoServer s;
  const std::string body = R"({"zones": []})";
  const std::string answer = post_raw(s.port(), auth() + json_type() + length(body.size()), body);
  EXPECT_CONTAINS(answer, "HTTP/1.1 200 OK\r\n");
  const json j = json::parse(body_of(answer));
  EXPECT_EQ(j["method"], "POST");
  EXPECT_EQ(j["body"], body);
  EXPECT_EQ(j["peer"], "127.0.0.1");
  EXPECT_TRUE(j["write"].get<bool>());
  // Bytes after Content-Length (a pipelined second request) are not part of the body.
  EXPECT_CONTAINS(post_raw(s.port(), auth() + json_type() + length(4), "{}  GET / HTTP/1.1"),
                  R"("body":"{}  ")");
  // A body sent in pieces, with "charset" in the type and the header names in another case.
  const int fd = connect_to(s.port());
  const std::string head = "POST /echo HTTP/1.1\r\nauthorization: Bearer " +
                           std::string(kWriteToken) +
                           "\r\ncontent-type: Application/JSON; charset=utf-8\r\ncontent-length: " +
                           std::to_string(body.size()) + "\r\n\r\n";
  ::send(fd, head.data(), head.size(), MSG_NOSIGNAL);
  for (const char c : body) {
    ::send(fd, &c, 1, MSG_NOSIGNAL);
    std::this_thread::sleep_for(2ms);
  }
  const std::string pieces = read_all(fd);
  ::close(fd);
  EXPECT_CONTAINS(pieces, "HTTP/1.1 200 OK\r\n");
  std::lock_guard<std::mutex> lock(s.mutex);
  EXPECT_EQ(s.last_body, body);
  EXPECT_EQ(s.posts, 3);
}

TEST(ViewServerPost, MalformedPostsGetTheirStatusAndNeverReachTheHandler) {
  EchoServer s;
  const int port = s.port();
  const std::string b = "{}";
  const std::string ok_head = json_type() + length(b.size());
  // No token, a wrong one, the token in the URL (never accepted for writes), a read token.
  EXPECT_CONTAINS(post_raw(port, ok_head, b), "HTTP/1.1 401 Unauthorized\r\n");
  EXPECT_CONTAINS(post_raw(port, "Authorization: Bearer write-token-0123456788\r\n" + ok_head, b),
                  "HTTP/1.1 401 Unauthorized\r\n");
  EXPECT_CONTAINS(request(port, "POST /echo?token=" + std::string(kWriteToken) + " HTTP/1.1\r\n" +
                                    ok_head + "\r\n" + b),
                  "HTTP/1.1 401 Unauthorized\r\n");
  EXPECT_CONTAINS(
      post_raw(port, "Authorization: Basic " + std::string(kWriteToken) + "\r\n" + ok_head, b),
      "HTTP/1.1 401 Unauthorized\r\n");
  // The framing: no length, two lengths, lengths that are not a plain decimal, chunked.
  EXPECT_CONTAINS(post_raw(port, auth() + json_type(), b), "HTTP/1.1 411 Length Required\r\n");
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + length(2) + length(2), b),
                  "HTTP/1.1 400 Bad Request\r\n");
  for (const char* bad : {"abc", "-1", "+2", "0x2", "2,2", "2 2", "", "99999999999999999999"})
    EXPECT_CONTAINS(post_raw(port, auth() + json_type() + "Content-Length: " + bad + "\r\n", b),
                    "HTTP/1.1 400 Bad Request\r\n")
        << "Content-Length: '" << bad << "'";
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + "Transfer-Encoding: chunked\r\n",
                           "2\r\n{}\r\n0\r\n\r\n"),
                  "HTTP/1.1 400 Bad Request\r\n");
  EXPECT_CONTAINS(
      post_raw(port, auth() + json_type() + length(2) + "Transfer-Encoding: chunked\r\n", b),
      "HTTP/1.1 400 Bad Request\r\n");
  // Too long (the limit is 1000 bytes here), announced or not sent at all.
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + length(1001), std::string(1001, ' ')),
                  "HTTP/1.1 413 Content Too Large\r\n");
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + length(100000000), ""),
                  "HTTP/1.1 413 Content Too Large\r\n");
  // Not JSON by its type, or two types; an Expect the server does not know.
  EXPECT_CONTAINS(post_raw(port, auth() + length(2), b), "HTTP/1.1 415 Unsupported Media Type");
  EXPECT_CONTAINS(post_raw(port, auth() + "Content-Type: text/plain\r\n" + length(2), b),
                  "HTTP/1.1 415 Unsupported Media Type");
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + json_type() + length(2), b),
                  "HTTP/1.1 415 Unsupported Media Type");
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + length(2) + "Expect: 200-ok\r\n", b),
                  "HTTP/1.1 417 Expectation Failed\r\n");
  // A body shorter than announced: 408 at the request deadline (500 ms here), from the connect.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_CONTAINS(post_raw(port, auth() + json_type() + length(10), "{}"),
                  "HTTP/1.1 408 Request Timeout\r\n");
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 3s);
  // Unknown path: 404 after the body; the head limit still holds for a POST.
  EXPECT_CONTAINS(request(port, "POST /elsewhere HTTP/1.1\r\n" + auth() + ok_head + "\r\n" + b),
                  "HTTP/1.1 404 Not Found\r\n");
  EXPECT_CONTAINS(
      post_raw(port, auth() + "X-Big: " + std::string(20000, 'a') + "\r\n" + ok_head, b),
      "HTTP/1.1 431 Request Header Fields Too Large\r\n");
  EXPECT_EQ(s.posts, 0);
}

// Mutated POST requests (fixed seed): every one gets a whole HTTP answer with a status line, and
// the handler only ever sees a body of exactly the announced length from a client with the token.
TEST(ViewServerPost, MutatedRequestsGetAnAnswerAndNeverABadBody) {
  ViewServerOptions o = loopback();
  o.rate_burst = 1000;
  o.rate_per_s = 1000;
  o.request_timeout_ms = 100;  // a body cut short waits this long for the rest
  EchoServer s(o);
  const std::string body = R"({"zones": [1, 2, 3]})";
  const std::string valid =
      "POST /echo HTTP/1.1\r\n" + auth() + json_type() + length(body.size()) + "\r\n" + body;
  cv::RNG rng(99);
  int answered = 0, ok = 0;
  for (int i = 0; i < 150; ++i) {
    std::string raw = valid;
    // Odd requests anywhere (head or body, any byte, or a byte dropped); even ones only a
    // printable byte of the body replaced, which must reach the handler as sent.
    const std::size_t body_at = raw.size() - body.size();
    for (int e = 0; e < 1 + rng.uniform(0, 3); ++e) {
      if (i % 2 == 0) {
        raw[body_at + static_cast<std::size_t>(rng.uniform(0, static_cast<int>(body.size())))] =
            static_cast<char>(rng.uniform(32, 127));
        continue;
      }
      const auto at = static_cast<std::size_t>(rng.uniform(0, static_cast<int>(raw.size())));
      if (rng.uniform(0, 2) == 0)
        raw[at] = static_cast<char>(rng.uniform(0, 256));
      else
        raw.erase(at, 1);
    }
    const std::string answer = request(s.port(), raw);
    if (answer.rfind("HTTP/1.1 ", 0) == 0 && answer.find("\r\n\r\n") != std::string::npos)
      ++answered;
    if (answer.rfind("HTTP/1.1 200", 0) == 0) {
      ++ok;
      const json j = json::parse(body_of(answer));
      EXPECT_TRUE(j["write"].get<bool>()) << raw;
      EXPECT_NE(raw.find(j["body"].get<std::string>()), std::string::npos) << raw;
    }
  }
  EXPECT_EQ(answered, 150);
  EXPECT_GE(ok, 75);  // every even one
  EXPECT_LT(ok, 150);
  // The echo handler throws on a body that is not UTF-8 (nlohmann's dump): a 500, and the server
  // goes on serving.
  const std::string latin1 = "{\"a\": \"\xe9\"}";
  EXPECT_CONTAINS(post_raw(s.port(), auth() + json_type() + length(latin1.size()), latin1),
                  "HTTP/1.1 500 Internal Server Error\r\n");
  EXPECT_CONTAINS(get(s.port(), "/echo"), "HTTP/1.1 200 OK\r\n");
}

TEST(ViewServerPost, ExpectContinueGetsAnInterimAnswerAndGetsGoToTheHandler) {
  EchoServer s;
  const int fd = connect_to(s.port());
  const std::string head =
      "POST /echo HTTP/1.1\r\n" + auth() + json_type() + length(2) + "Expect: 100-continue\r\n\r\n";
  ::send(fd, head.data(), head.size(), MSG_NOSIGNAL);
  EXPECT_CONTAINS(read_all(fd, "\r\n\r\n"), "HTTP/1.1 100 Continue\r\n\r\n");
  ::send(fd, "{}", 2, MSG_NOSIGNAL);
  EXPECT_CONTAINS(read_all(fd), "HTTP/1.1 200 OK\r\n");
  ::close(fd);
  // GET and HEAD of the handler's paths; other methods name POST as allowed.
  EXPECT_CONTAINS(get(s.port(), "/echo?a=1"), R"("query":"a=1")");
  EXPECT_CONTAINS(get(s.port(), "/echo"), R"("write":false)");
  EXPECT_EQ(body_of(request(s.port(), "HEAD /echo HTTP/1.1\r\n\r\n")), "");
  const std::string put = request(s.port(), "PUT /echo HTTP/1.1\r\nContent-Length: 0\r\n\r\n");
  EXPECT_CONTAINS(put, "HTTP/1.1 405 Method Not Allowed\r\n");
  EXPECT_CONTAINS(put, "Allow: GET, HEAD, POST\r\n");
  EXPECT_EQ(s.posts, 1);
}

TEST(ViewServerPost, WithoutAWriteTokenOrAHandlerPostIs405AndTokensAreChecked) {
  // The plain live view (no handler): POST stays 405, as before.
  ViewServer plain(loopback(), nullptr, content());
  EXPECT_CONTAINS(request(plain.port(),
                          "POST /echo HTTP/1.1\r\n" + auth() + json_type() + length(2) + "\r\n{}"),
                  "Allow: GET, HEAD\r\n");
  // A handler but no write token: no writes at all.
  ViewServerContent c = content();
  c.handle = [](const HttpRequest&) { return std::optional<HttpAnswer>(HttpAnswer{}); };
  ViewServer no_token(loopback(), nullptr, c);
  EXPECT_CONTAINS(
      request(no_token.port(), "POST /x HTTP/1.1\r\n" + json_type() + length(2) + "\r\n{}"),
      "HTTP/1.1 405 Method Not Allowed\r\n");
  // With a read token too: the write token passes the read check; the read token cannot write.
  ViewServerOptions o = loopback();
  o.token = "read-token-0123456789";
  EchoServer both(o);
  EXPECT_CONTAINS(post_raw(both.port(), auth() + json_type() + length(2), "{}"), "200 OK");
  EXPECT_CONTAINS(
      post_raw(both.port(),
               "Authorization: Bearer read-token-0123456789\r\n" + json_type() + length(2), "{}"),
      "HTTP/1.1 401 Unauthorized\r\n");
  EXPECT_CONTAINS(get(both.port(), "/echo"), "HTTP/1.1 401 Unauthorized\r\n");
  // The option's own checks.
  ViewServerOptions bad = loopback();
  bad.write_token = "short";
  EXPECT_THROW(bad.validate(), Error);
  bad.write_token = std::string(20, '/');
  EXPECT_THROW(bad.validate(), Error);
  bad.write_token = kWriteToken;
  bad.max_body_bytes = 17u << 20;
  EXPECT_THROW(bad.validate(), Error);
}

}  // namespace
}  // namespace headloc
