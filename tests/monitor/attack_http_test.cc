// Attacks on the live view's HTTP server (docs/safety.md, "What the attack
// suite covers"), on 127.0.0.1 only, each bounded in count and time: a /metrics
// flood from 16 clients while a frame loop runs at 30 Hz, slowloris connections
// that drip their request head, a client refused at the connection limit, a
// stream client that stops reading, a non-loopback bind without the explicit
// option, and the token.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/monitor/live_view.h"
#include "headloc/monitor/metrics.h"
#include "headloc/monitor/view_server.h"
#include "test_servers.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using testing_servers::run_command;
using testing_servers::wait_for;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "text: " << (text).substr(0, 400)

// CPU seconds this process has used (every thread: the server's and the test's clients).
double process_cpu_s() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}

int connect_to(int port, int rcvbuf = 0) { return testing_servers::connect_loopback(port, rcvbuf); }
using Answer = testing_servers::HttpAnswer;
Answer request(int port, const std::string& raw) {
  return testing_servers::http_exchange(port, raw);
}
std::string get(int port, const std::string& target, const std::string& headers = "") {
  return request(port, "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + headers + "\r\n")
      .bytes;
}

LiveViewGeometry geometry() {
  LiveViewGeometry g;
  g.K = cv::Matx33d(500, 0, 320, 0, 500, 240, 0, 0, 1);
  g.floor = cv::Vec4d(0, -1, 0, 1.5);
  g.hazard_left = cv::Vec3d(0, 0.5, 4.0);
  g.zones = {{"danger", ZoneKind::kStop, 1.0}};
  return g;
}

// Feeds the view a 640x480 frame every 10 ms (only taken while somebody
// watches).
class Feeder {
 public:
  explicit Feeder(LiveView& view) {
    thread_ = std::thread([this, &view] {
      const cv::Mat image(480, 640, CV_8UC3, cv::Scalar(90, 90, 90));
      MonitorStep s;
      s.state = SafetyState::kSlow;
      for (int i = 0; i < 6000 && !stop_; ++i) {  // at most 60 s
        s.frame = std::to_string(i);
        view.submit(s, image, true, 1.0);
        std::this_thread::sleep_for(10ms);
      }
    });
  }
  ~Feeder() {
    stop_ = true;
    thread_.join();
  }

 private:
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

FrameTiming timing() {
  FrameTiming t;
  t.stages = {{"rectify", 2.0}, {"disparity", 20.0}, {"heads", 8.0}};
  t.perception_ms = 30;
  t.monitor_ms = 0.5;
  t.outputs_ms = 0.5;
  t.processing_ms = 31;
  t.response_ms = 45;
  return t;
}

struct LoopCost {
  double median_ms = 0, p99_ms = 0,
         max_ms = 0;         // one frame: work + metrics + view
  double record_max_ms = 0;  // RunMetrics::record_frame alone
  int late = 0;              // frames over the 33 ms period
};

// A fixed amount of arithmetic (the frame's "perception"): its wall time grows
// when the processing thread is starved of CPU.
double work(long iterations) {
  volatile double acc = 0;
  for (long i = 0; i < iterations; ++i) acc = acc + std::sqrt(static_cast<double>(i));
  return acc;
}

// Iterations that take about `ms` on this machine (the fastest of 5 tries: the
// least disturbed).
long calibrate(double ms) {
  double best = 1e9;
  for (int i = 0; i < 5; ++i) {
    const auto t0 = Clock::now();
    work(1000000);
    best = std::min(best, ms_since(t0));
  }
  return static_cast<long>(1000000 * ms / std::max(0.01, best));
}

// The processing thread: a 30 Hz loop of a fixed workload, record_frame and a
// view submit, `frames` frames, each timed.
LoopCost frame_loop(RunMetrics& metrics, LiveView& view, int frames, long iterations) {
  std::vector<double> cost;
  LoopCost c;
  const cv::Mat image(480, 640, CV_8UC3, cv::Scalar(90, 90, 90));
  MonitorStep step;
  step.state = SafetyState::kClear;
  auto next = Clock::now();
  for (int i = 0; i < frames; ++i) {
    step.frame = std::to_string(i);
    const auto t0 = Clock::now();
    work(iterations);
    const auto t1 = Clock::now();
    metrics.record_frame(step, timing());
    c.record_max_ms = std::max(c.record_max_ms, ms_since(t1));
    view.submit(step, image, true, 40);
    cost.push_back(ms_since(t0));
    if (cost.back() > 33) ++c.late;
    next += 33ms;
    std::this_thread::sleep_until(next);
  }
  std::sort(cost.begin(), cost.end());
  c.median_ms = cost[cost.size() / 2];
  c.p99_ms = cost[std::min(cost.size() - 1, static_cast<std::size_t>(0.99 * cost.size()))];
  c.max_ms = cost.back();
  return c;
}

// 16 clients, each up to 1000 requests for /metrics, back to back, until
// `stop`.
struct Flood {
  std::atomic<int> ok{0}, limited{0}, other{0}, retry_after{0};
  std::vector<std::thread> threads;
  std::atomic<bool> stop{false};
  Flood(int port) {
    for (int t = 0; t < 16; ++t)
      threads.emplace_back([this, port] {
        for (int i = 0; i < 1000 && !stop; ++i) {
          const std::string a = get(port, "/metrics");
          if (a.rfind("HTTP/1.1 200 ", 0) == 0) {
            ++ok;
          } else if (a.rfind("HTTP/1.1 429 ", 0) == 0) {
            ++limited;
            if (a.find("\r\nRetry-After: ") != std::string::npos) ++retry_after;
          } else {
            ++other;
          }
        }
      });
  }
  ~Flood() { join(); }
  void join() {
    stop = true;
    for (auto& t : threads)
      if (t.joinable()) t.join();
  }
};

TEST(AttackHttp, AMetricsFloodIsRateLimitedAndCostsTheFrameLoopNothing) {
  RunMetrics metrics;
  LiveView view(geometry());
  std::atomic<int> computed{0};
  ViewServerContent content;
  content.metrics_json = [&] {
    ++computed;
    return metrics_json(metrics.snapshot());
  };
  content.state = [&] { return std::string(to_string(metrics.snapshot().state)); };
  ViewServerOptions o;
  o.port = 0;
  ViewServer server(o, &view, content);
  // A viewer, as in the field: the stream makes submit() copy and the view
  // thread encode.
  const int viewer = connect_to(server.port());
  const std::string req = "GET /stream.mjpg HTTP/1.1\r\n\r\n";
  ::send(viewer, req.data(), req.size(), MSG_NOSIGNAL);
  std::atomic<bool> reading{true};
  std::thread drain([&] {
    char buf[65536];
    for (int i = 0; i < 3000 && reading; ++i) {  // at most 30 s
      pollfd p{viewer, POLLIN, 0};
      if (::poll(&p, 1, 10) > 0 && ::recv(viewer, buf, sizeof(buf), 0) <= 0) break;
    }
  });
  ASSERT_TRUE(wait_for([&] { return view.wants_frames(); }, 10s));

  const long iterations = calibrate(10);  // about 10 ms of work per frame
  const LoopCost quiet = frame_loop(metrics, view, 60, iterations);
  const int computed_before = computed;
  const auto flood_start = Clock::now();
  const double cpu_start = process_cpu_s();
  Flood flood(server.port());
  const LoopCost flooded = frame_loop(metrics, view, 90, iterations);
  const double flood_s = ms_since(flood_start) / 1000;
  flood.join();
  const double flood_cpu_s = process_cpu_s() - cpu_start;
  reading = false;
  drain.join();
  ::close(viewer);
  const int answered = flood.ok + flood.limited + flood.other;
  std::printf(
      "frame loop (10 ms work + record_frame + view submit, 30 Hz), "
      "ms: quiet median %.2f p99 "
      "%.2f max %.2f, %d of 60 over 33 ms; flooded median %.2f p99 "
      "%.2f max %.2f, %d of 90 over "
      "33 ms; record_frame max %.3f ms\nflood: %.1f s, %d requests "
      "(%.0f/s): %d answered 200, %d "
      "answered 429, %d other; metrics JSON computed %d times; process CPU %.2f s (%.0f us per "
      "request, clients included)\n",
      quiet.median_ms, quiet.p99_ms, quiet.max_ms, quiet.late, flooded.median_ms, flooded.p99_ms,
      flooded.max_ms, flooded.late, flooded.record_max_ms, flood_s, answered, answered / flood_s,
      flood.ok.load(), flood.limited.load(), flood.other.load(), computed - computed_before,
      flood_cpu_s, 1e6 * flood_cpu_s / std::max(1, answered));

  // Per client address: at most the burst plus the rate; the rest get 429 with
  // Retry-After.
  EXPECT_LE(flood.ok, o.rate_burst + static_cast<int>(o.rate_per_s * flood_s) + 5);
  EXPECT_GT(flood.limited, 0);
  EXPECT_EQ(flood.retry_after, flood.limited);
  // A flooding client may rarely see something else (a reset once more than 64 refused
  // connections are lingering at once, a backlog overflow on a loaded machine: 1 of ~2400 in CI
  // at -j2); a client refused at the connection limit always gets its 503 (tested below).
  EXPECT_LE(flood.other, std::max(1, answered / 100));
  // The JSON is computed at most once per cache period, whatever the flood.
  EXPECT_LE(computed - computed_before, static_cast<int>(flood_s * 1000 / o.metrics_cache_ms) + 3);
  // The frame loop never waits for the server: record_frame only copies numbers under the lock
  // (a generous bound: on a loaded 2-core machine a thread can be preempted for tens of ms).
  EXPECT_LT(flooded.record_max_ms, 250.0);
}

TEST(AttackHttp, SlowlorisDoesNotLockOutALegitimateClient) {
  LiveView view(geometry());
  ViewServerContent content;
  content.metrics_json = [] { return std::string("{}"); };
  ViewServerOptions o;
  o.port = 0;
  ViewServer server(o, &view, content);
  // 24 connections (more than max_clients) that drip their request head, a byte
  // per 100 ms.
  std::vector<int> slow;
  for (int i = 0; i < 24; ++i) {
    const int fd = connect_to(server.port());
    ASSERT_GE(fd, 0);
    ::send(fd, "GET / HTTP/1.1\r\nX-", 18, MSG_NOSIGNAL);
    slow.push_back(fd);
  }
  std::atomic<bool> dripping{true};
  std::thread drip([&] {
    for (int i = 0; i < 100 && dripping; ++i) {  // at most 10 s
      for (const int fd : slow) ::send(fd, "a", 1, MSG_NOSIGNAL | MSG_DONTWAIT);
      std::this_thread::sleep_for(100ms);
    }
  });
  ASSERT_TRUE(wait_for([&] { return server.clients() >= o.max_clients; }, 10s));
  // A legitimate client is served at once, while the attack goes on.
  const auto t0 = Clock::now();
  const std::string answer = get(server.port(), "/metrics");
  const double took_ms = ms_since(t0);
  EXPECT_CONTAINS(answer, "HTTP/1.1 200 OK\r\n");
  EXPECT_LT(took_ms, 2000);
  // The head deadline ends every dripping connection.
  EXPECT_TRUE(wait_for([&] { return server.clients() == 0; }, 15s))
      << server.clients() << " connections still open";
  dripping = false;
  drip.join();
  for (const int fd : slow) ::close(fd);
}

TEST(AttackHttp, AClientRefusedAtTheLimitGets503WithRetryAfterNotAReset) {
  LiveView view(geometry());
  ViewServerContent content;
  content.metrics_json = [] { return std::string("{}"); };
  ViewServerOptions o;
  o.port = 0;
  o.max_clients = 2;
  ViewServer server(o, &view, content);
  Feeder feeder(view);
  // Two stream viewers that read hold both slots.
  std::atomic<bool> reading{true};
  std::vector<std::thread> viewers;
  for (int v = 0; v < 2; ++v)
    viewers.emplace_back([&] {
      const int fd = connect_to(server.port());
      const std::string req = "GET /stream.mjpg HTTP/1.1\r\n\r\n";
      ::send(fd, req.data(), req.size(), MSG_NOSIGNAL);
      char buf[65536];
      for (int i = 0; i < 3000 && reading; ++i) {
        pollfd p{fd, POLLIN, 0};
        if (::poll(&p, 1, 10) > 0 && ::recv(fd, buf, sizeof(buf), 0) <= 0) break;
      }
      ::close(fd);
    });
  // Both past their request head (a slot still waiting for its head would be
  // given away).
  ASSERT_TRUE(wait_for([&] { return server.requests() >= 2 && server.clients() == 2; }, 10s));
  ASSERT_TRUE(wait_for([&] { return view.encoded() > 2; }, 10s));
  for (int i = 0; i < 10; ++i) {
    const Answer a = request(server.port(), "GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
    EXPECT_FALSE(a.reset) << "try " << i << ": " << a.bytes;
    EXPECT_CONTAINS(a.bytes, "HTTP/1.1 503 Service Unavailable\r\n");
    EXPECT_CONTAINS(a.bytes, "\r\nRetry-After: ");
  }
  reading = false;
  for (auto& t : viewers) t.join();
}

TEST(AttackHttp, AStreamClientThatStopsReadingIsDroppedAfterFiveSeconds) {
  LiveView view(geometry());
  ViewServerContent content;
  content.metrics_json = [] { return std::string("{}"); };
  ViewServerOptions o;
  o.port = 0;
  ASSERT_EQ(o.send_timeout_ms, 5000);  // the documented 5 s
  ViewServer server(o, &view, content);
  Feeder feeder(view);
  // Reads the stream for 2 s (the server's socket buffer grows as on a good
  // link), then stops.
  const int fd = connect_to(server.port(), 16384);
  const std::string req = "GET /stream.mjpg HTTP/1.1\r\n\r\n";
  ::send(fd, req.data(), req.size(), MSG_NOSIGNAL);
  char buf[65536];
  std::size_t got = 0;
  for (const auto end = Clock::now() + 2s; Clock::now() < end;) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 10) <= 0) continue;
    const ssize_t k = ::recv(fd, buf, sizeof(buf), 0);
    ASSERT_GT(k, 0);
    got += static_cast<std::size_t>(k);
  }
  ASSERT_GT(got, 0u);
  const auto stopped = Clock::now();
  ASSERT_TRUE(wait_for([&] { return server.clients() == 0; }, 40s)) << "still connected after 40 s";
  const double dropped_after_s = ms_since(stopped) / 1000;
  std::printf("a stream client that stopped reading was dropped after %.2f s\n", dropped_after_s);
  EXPECT_GE(dropped_after_s, 4.0);
  EXPECT_LE(dropped_after_s, 7.0);
  ::close(fd);
}

TEST(AttackHttp, ANonLoopbackBindNeedsTheExplicitOptionAndAToken) {
  ViewServerOptions o;
  o.bind_address = "0.0.0.0";  // validated only: never bound
  try {
    o.validate();
    ADD_FAILURE() << "0.0.0.0 accepted without --view-allow-remote";
  } catch (const OptionError& e) {
    EXPECT_CONTAINS(std::string(e.what()), "--view-allow-remote");
  }
  o.allow_remote = true;
  try {
    o.validate();
    ADD_FAILURE() << "0.0.0.0 accepted without a token";
  } catch (const OptionError& e) {
    EXPECT_CONTAINS(std::string(e.what()), "--view-token");
  }
  o.token = "0123456789abcdef0123";
  EXPECT_NO_THROW(o.validate());
  EXPECT_TRUE(is_loopback_address("127.0.0.1"));
  EXPECT_TRUE(is_loopback_address("127.1.2.3"));
  EXPECT_FALSE(is_loopback_address("0.0.0.0"));
  EXPECT_FALSE(is_loopback_address("192.168.1.10"));
  // The program refuses it before reading anything.
  std::string out;
  EXPECT_EQ(run_command(std::string(HEADLOC_MONITOR_BIN) +
                            " --config /nonexistent.yaml --replay /nonexistent --view-port 0 "
                            "--view-bind 0.0.0.0",
                        &out),
            1);
  EXPECT_CONTAINS(out, "--view-allow-remote");
  // With the option but no token: refused too.
  EXPECT_EQ(run_command(std::string(HEADLOC_MONITOR_BIN) +
                            " --config /nonexistent.yaml --replay /nonexistent --view-port 0 "
                            "--view-bind 0.0.0.0 --view-allow-remote",
                        &out),
            1);
  EXPECT_CONTAINS(out, "--view-token");
}

TEST(AttackHttp, ATokenIsEnforcedOnEveryEndpoint) {
  LiveView view(geometry());
  ViewServerContent content;
  content.metrics_json = [] { return std::string("{\"state\": \"CLEAR\"}"); };
  content.state = [] { return std::string("CLEAR"); };
  ViewServerOptions o;
  o.port = 0;  // loopback: a token set is enforced wherever the server listens
  o.token = "s3cret-Token_0123456789";
  ViewServer server(o, &view, content);
  Feeder feeder(view);
  const int port = server.port();
  for (const char* path : {"/", "/metrics", "/snapshot.jpg", "/stream.mjpg", "/nothing"}) {
    const std::string a = get(port, path);
    EXPECT_CONTAINS(a, "HTTP/1.1 401 Unauthorized\r\n");
    EXPECT_CONTAINS(a, "WWW-Authenticate: Bearer");
    EXPECT_CONTAINS(get(port, std::string(path) + "?token=s3cret-Token_012345678"),
                    "HTTP/1.1 401 Unauthorized\r\n");
    EXPECT_CONTAINS(get(port, path, "Authorization: Bearer wrong-token-0123456789\r\n"),
                    "HTTP/1.1 401 Unauthorized\r\n");
  }
  EXPECT_CONTAINS(get(port, "/metrics?token=s3cret-Token_0123456789"), "HTTP/1.1 200 OK\r\n");
  EXPECT_CONTAINS(get(port, "/metrics?a=1&token=s3cret-Token_0123456789"), "HTTP/1.1 200 OK\r\n");
  EXPECT_CONTAINS(get(port, "/snapshot.jpg", "authorization: Bearer s3cret-Token_0123456789\r\n"),
                  "HTTP/1.1 200 OK\r\n");
  // The page's own links carry the token (the browser sends it back).
  const std::string page = get(port, "/?token=s3cret-Token_0123456789");
  EXPECT_CONTAINS(page, "HTTP/1.1 200 OK\r\n");
  EXPECT_CONTAINS(page, "src=\"/stream.mjpg?token=s3cret-Token_0123456789\"");
  EXPECT_CONTAINS(page, "fetch('/metrics?token=s3cret-Token_0123456789'");
  // Short or odd tokens are refused.
  ViewServerOptions bad = o;
  bad.token = "short";
  EXPECT_THROW(bad.validate(), OptionError);
  bad.token = "has a space in it, 0123456789";
  EXPECT_THROW(bad.validate(), OptionError);
}

}  // namespace
}  // namespace headloc
