// How many cells one broker takes: K monitors' MqttPublisher (the monitor's own client) publish
// their state to one Mosquitto broker on 127.0.0.1 at a fixed rate each (30/s = a state message
// on every frame, the worst case; a monitor normally publishes a few per minute), and one
// supervisor subscribed to "<plant>/+/state" receives them. For each K: messages sent and
// received, loss, delivery latency (median, p99, max) and the broker's CPU use.
//
//   mqtt-fanin [--cells 10,50,100,200] [--rate 30] [--seconds 5]
//
// The broker is started here (mosquitto -p PORT, loopback only) and stopped at the end.
#include <mosquitto.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/monitor/mqtt_publisher.h"
#include "headloc/monitor/output_options.h"

extern char** environ;
using namespace headloc;
using Clock = std::chrono::steady_clock;

namespace {

std::int64_t now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(Clock::now().time_since_epoch())
      .count();
}

int free_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  if (fd < 0 || bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    std::perror("mqtt-fanin: picking a free loopback port");
    std::exit(1);
  }
  close(fd);
  return ntohs(a.sin_port);
}

// utime + stime of a process, seconds.
double cpu_s(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string s;
  std::getline(f, s);
  std::istringstream in(s.substr(s.rfind(')') + 2));
  std::string field;
  double ut = 0, st = 0;
  for (int i = 3; i <= 15 && in >> field; ++i) {
    if (i == 14) ut = std::stod(field);
    if (i == 15) st = std::stod(field);
  }
  return (ut + st) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

struct Supervisor {
  mosquitto* mosq = nullptr;
  std::mutex mutex;
  std::vector<double> latency_ms;
  std::atomic<std::uint64_t> received{0};
  std::atomic<bool> subscribed{false};
};

// The rounds to run: monitor counts, messages per second each, seconds per round. False after
// --help or --version; throws OptionError for a bad or unknown option.
struct FaninOptions {
  std::vector<int> cells = {10, 50, 100, 200};
  double rate = 30, seconds = 5;
};

bool parse_options(int argc, char** argv, FaninOptions& o) {
  std::vector<int>& cells = o.cells;
  double& rate = o.rate;
  double& seconds = o.seconds;
  namespace po = boost::program_options;
  std::string cell_list = "10,50,100,200";
  po::options_description desc("mqtt-fanin options");
  desc.add_options()("cells", po::value(&cell_list)->default_value(cell_list),
                     "comma list of monitor counts K, one round each")(
      "rate", headloc::app::value_with_default(&rate), "state messages per second per monitor")(
      "seconds", headloc::app::value_with_default(&seconds), "length of each round, seconds");
  po::variables_map vm;
  if (!headloc::app::parse_command_line(
          argc, argv, desc, vm, "mqtt-fanin [--cells 10,50,100,200] [--rate 30] [--seconds 5]"))
    return 0;
  cells.clear();
  std::stringstream ss(cell_list);
  for (std::string item; std::getline(ss, item, ',');) {
    std::size_t used = 0;
    int k = 0;
    try {
      k = std::stoi(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    headloc::require_option(used == item.size() && k >= 1 && k <= 10000, "--cells", cell_list,
                            "a comma list of counts 1..10000");
    cells.push_back(k);
  }
  headloc::require_option(rate > 0 && rate <= 1000, "--rate", std::to_string(rate),
                          "(0, 1000] messages per second");
  headloc::require_option(seconds > 0 && seconds <= 3600, "--seconds", std::to_string(seconds),
                          "(0, 3600] seconds");
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  FaninOptions options;
  try {
    if (!parse_options(argc, argv, options)) return 0;
  } catch (const headloc::Error& e) {
    std::cerr << "mqtt-fanin: error: " << e.what() << "\n";
    return headloc::app::kExitBadInput;
  }
  const std::vector<int>& cells = options.cells;
  const double rate = options.rate, seconds = options.seconds;
  signal(SIGPIPE, SIG_IGN);
  const int port = free_port();
  const std::string p = std::to_string(port);
  const char* broker_argv[] = {"/usr/sbin/mosquitto", "-p", p.c_str(), nullptr};
  pid_t broker = -1;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", 0x1, 0);
  posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", 0x1, 0);
  if (posix_spawn(&broker, broker_argv[0], &actions, nullptr, const_cast<char**>(broker_argv),
                  environ) != 0) {
    std::cerr << "mqtt-fanin: cannot start /usr/sbin/mosquitto (Debian package mosquitto)\n";
    return 1;
  }
  posix_spawn_file_actions_destroy(&actions);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));

  mosquitto_lib_init();
  std::printf("broker: mosquitto on 127.0.0.1:%d; %.0f state messages/s per cell, QoS 1, %.0f s\n",
              port, rate, seconds);
  std::printf("%6s %9s %9s %7s %9s %9s %9s %11s\n", "cells", "sent", "received", "loss%", "p50 ms",
              "p99 ms", "max ms", "broker CPU%");
  for (const int k : cells) {
    Supervisor sup;
    sup.mosq = mosquitto_new("bench-supervisor", true, &sup);
    mosquitto_message_callback_set(sup.mosq, [](mosquitto*, void* self,
                                                const mosquitto_message* m) {
      auto* s = static_cast<Supervisor*>(self);
      if (m->retain) return;  // the retained copy of an earlier round
      const std::string payload(static_cast<const char*>(m->payload),
                                static_cast<size_t>(m->payloadlen));
      const auto at = payload.find("\"sent_us\": ");
      if (at == std::string::npos) return;
      const double ms = static_cast<double>(now_us() - std::stoll(payload.substr(at + 11))) / 1e3;
      std::lock_guard<std::mutex> lock(s->mutex);
      s->latency_ms.push_back(ms);
      ++s->received;
    });
    mosquitto_subscribe_callback_set(sup.mosq, [](mosquitto*, void* self, int, int, const int*) {
      static_cast<Supervisor*>(self)->subscribed = true;
    });
    mosquitto_connect(sup.mosq, "127.0.0.1", port, 30);
    mosquitto_subscribe(sup.mosq, nullptr, "bench/+/state", 1);
    mosquitto_loop_start(sup.mosq);
    std::vector<std::unique_ptr<MqttPublisher>> pubs;
    for (int c = 0; c < k; ++c) {
      MqttOptions o;
      o.port = port;
      o.topic_prefix = "bench/cell" + std::to_string(c);
      pubs.push_back(std::make_unique<MqttPublisher>(o));
    }
    const auto ready_by = Clock::now() + std::chrono::seconds(20);
    while (Clock::now() < ready_by &&
           (!sup.subscribed ||
            std::any_of(pubs.begin(), pubs.end(), [](const auto& m) { return !m->connected(); })))
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    // Padding makes the message the size of a real state message (~200 bytes).
    const std::string pad(120, 'x');
    std::uint64_t sent = 0;
    const double cpu0 = cpu_s(broker);
    const auto t0 = Clock::now();
    const auto period = std::chrono::duration<double>(1.0 / rate);
    for (int tick = 0; tick < static_cast<int>(seconds * rate); ++tick) {
      std::this_thread::sleep_until(t0 +
                                    std::chrono::duration_cast<Clock::duration>(period * tick));
      for (auto& m : pubs) {
        m->publish_state("{\"state\": \"CLEAR\", \"nearest_m\": null, \"pad\": \"" + pad +
                         "\", \"sent_us\": " + std::to_string(now_us()) + "}");
        ++sent;
      }
    }
    const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
    const double cpu = cpu_s(broker) - cpu0;
    const auto drain_by = Clock::now() + std::chrono::seconds(5);
    while (Clock::now() < drain_by && sup.received < sent)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    pubs.clear();
    mosquitto_disconnect(sup.mosq);
    mosquitto_loop_stop(sup.mosq, false);
    std::vector<double> lat;
    {
      std::lock_guard<std::mutex> lock(sup.mutex);
      lat = sup.latency_ms;
    }
    mosquitto_destroy(sup.mosq);
    std::sort(lat.begin(), lat.end());
    const auto q = [&](double f) {
      return lat.empty() ? 0.0
                         : lat[std::min(lat.size() - 1,
                                        static_cast<size_t>(f * static_cast<double>(lat.size())))];
    };
    std::printf(
        "%6d %9llu %9llu %7.2f %9.2f %9.2f %9.2f %11.1f\n", k,
        static_cast<unsigned long long>(sent), static_cast<unsigned long long>(sup.received.load()),
        sent ? 100.0 * (1.0 - static_cast<double>(sup.received) / static_cast<double>(sent)) : 0.0,
        q(0.5), q(0.99), lat.empty() ? 0.0 : lat.back(), 100.0 * cpu / wall);
    std::fflush(stdout);
  }
  mosquitto_lib_cleanup();
  kill(broker, SIGTERM);
  int status = 0;
  waitpid(broker, &status, 0);
  return 0;
}
