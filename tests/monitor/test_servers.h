// Test fixtures for the monitor's network outputs: a real mosquitto broker on a random free
// loopback port (started and killed by the fixture), a libmosquitto subscriber, and a helper to
// run a command and capture its output. Everything binds to 127.0.0.1; every wait is bounded.
#pragma once

#include <arpa/inet.h>
#include <mosquitto.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

#include "../common/command.h"

namespace headloc::testing_servers {

// A currently free TCP port on 127.0.0.1 (bound to port 0, then released).
inline int free_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t len = sizeof(a);
  getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  close(fd);
  return ntohs(a.sin_port);
}

inline bool port_accepts(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  const bool ok = connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0;
  close(fd);
  return ok;
}

// Polls cond every 10 ms until it holds or timeout passes.
inline bool wait_for(const std::function<bool()>& cond, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (cond()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return cond();
}

// mosquitto -p PORT (loopback only: mosquitto 2 without a config file listens on localhost), or
// mosquitto -c CONFIG for a broker configured by the test (TLS, passwords; its listener must name
// 127.0.0.1 and PORT).
class Broker {
 public:
  explicit Broker(int port, std::string config_file = "")
      : port_(port), config_file_(std::move(config_file)) {
    start();
  }
  ~Broker() { stop(); }
  void start() {
    const std::string p = std::to_string(port_);
    const char* argv_port[] = {"/usr/sbin/mosquitto", "-p", p.c_str(), nullptr};
    const char* argv_config[] = {"/usr/sbin/mosquitto", "-c", config_file_.c_str(), nullptr};
    const char** argv = config_file_.empty() ? argv_port : argv_config;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", 0x1 /*O_WRONLY*/, 0);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", 0x1, 0);
    posix_spawn(&pid_, argv[0], &actions, nullptr, const_cast<char**>(argv), environ);
    posix_spawn_file_actions_destroy(&actions);
    ready_ = wait_for([&] { return port_accepts(port_); }, std::chrono::seconds(10));
  }
  void stop() { end(SIGTERM); }
  // The broker vanishes at once (no clean shutdown, no last packets): SIGKILL.
  void kill_now() { end(SIGKILL); }
  // The broker hangs: the process stays, its sockets stay open, nothing is read or answered.
  void freeze() {
    if (pid_ > 0) ::kill(pid_, SIGSTOP);
  }
  bool ready() const { return ready_; }
  int port() const { return port_; }

 private:
  void end(int signal) {
    if (pid_ <= 0) return;
    ::kill(pid_, signal);
    if (signal != SIGKILL) ::kill(pid_, SIGCONT);  // a frozen broker must see the SIGTERM
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  int port_;
  std::string config_file_;
  pid_t pid_ = -1;
  bool ready_ = false;
};

struct Message {
  std::string topic, payload;
  bool retained = false;
};

// How a Subscriber reaches its broker: plain by default, or TLS and/or a user name.
struct SubscriberOptions {
  std::string ca_file, cert_file, key_file;  // TLS when ca_file is set
  std::string username, password;
};

// A libmosquitto subscriber to "<prefix>/#" collecting every message. It connects and subscribes
// on its own thread; subscribed() tells when the broker acknowledged the subscription (from then
// on the retained messages are on their way and every new one reaches it).
class Subscriber {
 public:
  Subscriber(int port, const std::string& topic, const SubscriberOptions& o = {}) : topic_(topic) {
    mosquitto_lib_init();
    mosq_ = mosquitto_new(nullptr, true, this);
    if (!o.ca_file.empty())
      mosquitto_tls_set(mosq_, o.ca_file.c_str(), nullptr,
                        o.cert_file.empty() ? nullptr : o.cert_file.c_str(),
                        o.key_file.empty() ? nullptr : o.key_file.c_str(), nullptr);
    if (!o.username.empty())
      mosquitto_username_pw_set(mosq_, o.username.c_str(), o.password.c_str());
    mosquitto_connect_callback_set(mosq_, [](mosquitto* m, void* self, int rc) {
      if (rc == 0)
        mosquitto_subscribe(m, nullptr, static_cast<Subscriber*>(self)->topic_.c_str(), 1);
    });
    mosquitto_subscribe_callback_set(mosq_, [](mosquitto*, void* self, int, int, const int*) {
      static_cast<Subscriber*>(self)->subscribed_ = true;
    });
    mosquitto_message_callback_set(mosq_, [](mosquitto*, void* self, const mosquitto_message* msg) {
      auto* s = static_cast<Subscriber*>(self);
      std::lock_guard<std::mutex> lock(s->mutex_);
      s->messages_.push_back({msg->topic,
                              std::string(static_cast<const char*>(msg->payload),
                                          static_cast<std::size_t>(msg->payloadlen)),
                              msg->retain});
    });
    // Asynchronous: a refused or slow connection is retried by the loop thread (every second)
    // instead of leaving a subscriber that never connects.
    mosquitto_connect_async(mosq_, "127.0.0.1", port, 10);
    mosquitto_loop_start(mosq_);
  }
  ~Subscriber() {
    mosquitto_disconnect(mosq_);
    mosquitto_loop_stop(mosq_, true);
    mosquitto_destroy(mosq_);
    mosquitto_lib_cleanup();
  }
  bool subscribed() const { return subscribed_; }
  bool wait_subscribed(std::chrono::milliseconds timeout) {
    return wait_for([&] { return subscribed(); }, timeout);
  }
  std::vector<Message> messages() {
    std::lock_guard<std::mutex> lock(mutex_);
    return messages_;
  }
  // The last message whose topic ends with suffix (false if none yet).
  bool last_message(const std::string& suffix, Message* found) {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = messages_.rbegin(); it != messages_.rend(); ++it)
      if (ends_with(it->topic, suffix)) {
        *found = *it;
        return true;
      }
    return false;
  }
  // Waits for a message whose topic ends with suffix and whose payload contains part.
  bool wait_message(const std::string& suffix, const std::string& part,
                    std::chrono::milliseconds timeout, Message* found = nullptr) {
    return wait_for(
        [&] {
          for (const Message& m : messages())
            if (ends_with(m.topic, suffix) && m.payload.find(part) != std::string::npos) {
              if (found) *found = m;
              return true;
            }
          return false;
        },
        timeout);
  }
  // Waits until the LAST message on suffix contains part (what the broker holds now, not merely
  // something seen once).
  bool wait_last(const std::string& suffix, const std::string& part,
                 std::chrono::milliseconds timeout, Message* found = nullptr) {
    return wait_for(
        [&] {
          Message m;
          if (!last_message(suffix, &m) || m.payload.find(part) == std::string::npos) return false;
          if (found) *found = m;
          return true;
        },
        timeout);
  }

 private:
  static bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
  }
  std::string topic_;
  mosquitto* mosq_ = nullptr;
  std::atomic<bool> subscribed_{false};
  std::mutex mutex_;
  std::vector<Message> messages_;
};

// Runs a command line, returns its exit status and stdout (+stderr).
inline int run_command(const std::string& command, std::string* output) {
  test::CommandResult r = test::run_shell(command);
  *output = std::move(r.output);
  return r.status;
}

// Throwaway TLS material made with openssl in dir (which must exist): a CA, a server
// certificate for 127.0.0.1/localhost signed by it, a client certificate signed by it, a
// self-signed "rogue" client certificate from no trusted CA, and a mosquitto password file with
// user "headloc", password "s3cret". EC P-256 keys: quick to make on a loaded machine.
struct TlsFiles {
  std::string dir, ca, server_cert, server_key, client_cert, client_key, rogue_cert, rogue_key;
  std::string passwd;
  bool ok = false;
  std::string log;  // the commands' output when !ok
};

inline TlsFiles make_tls_files(const std::string& dir) {
  TlsFiles f;
  f.dir = dir;
  f.ca = dir + "/ca.crt";
  f.server_cert = dir + "/server.crt";
  f.server_key = dir + "/server.key";
  f.client_cert = dir + "/client.crt";
  f.client_key = dir + "/client.key";
  f.rogue_cert = dir + "/rogue.crt";
  f.rogue_key = dir + "/rogue.key";
  f.passwd = dir + "/passwd";
  const std::string ec = " -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes";
  const std::string cmd =
      "set -e; cd '" + dir + "'; " + "openssl req -x509" + ec +
      " -days 2 -subj /CN=headloc-test-ca -keyout ca.key -out ca.crt; " + "openssl req" + ec +
      " -subj /CN=127.0.0.1 -keyout server.key -out server.csr; " +
      "printf 'subjectAltName=IP:127.0.0.1,DNS:localhost\\nextendedKeyUsage=serverAuth\\n' " +
      "> server.ext; " +
      "openssl x509 -req -in server.csr -CA ca.crt -CAkey ca.key -CAcreateserial -days 2 " +
      "-extfile server.ext -out server.crt; " + "openssl req" + ec +
      " -subj /CN=headloc-monitor -keyout client.key -out client.csr; " +
      "printf 'extendedKeyUsage=clientAuth\\n' > client.ext; " +
      "openssl x509 -req -in client.csr -CA ca.crt -CAkey ca.key -CAcreateserial -days 2 " +
      "-extfile client.ext -out client.crt; " + "openssl req -x509" + ec +
      " -days 2 -subj /CN=rogue -keyout rogue.key -out rogue.crt; " +
      ": > passwd; mosquitto_passwd -b passwd headloc s3cret; " +
      "chmod 0644 *";  // the broker may run as another user (mosquitto drops root)
  f.ok = run_command("(" + cmd + ")", &f.log) == 0;
  return f;
}

// A mosquitto config for 127.0.0.1:port with the given listener lines (cafile, certfile,
// require_certificate, ...) and, when passwd is set, only that password file's users; written to
// dir/name, whose path is returned. "user root" keeps a broker started as root from switching to
// the mosquitto user (who could not read the test's files); ignored when not root.
inline std::string write_broker_config(const std::string& dir, const std::string& name, int port,
                                       const std::string& listener_lines,
                                       const std::string& passwd = "") {
  const std::string path = dir + "/" + name;
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) return "";
  std::fprintf(f, "user root\nper_listener_settings false\npersistence false\n");
  if (passwd.empty())
    std::fprintf(f, "allow_anonymous true\n");
  else
    std::fprintf(f, "allow_anonymous false\npassword_file %s\n", passwd.c_str());
  std::fprintf(f, "listener %d 127.0.0.1\n%s", port, listener_lines.c_str());
  std::fclose(f);
  return path;
}

// A TCP connection to 127.0.0.1:port (-1 if refused); rcvbuf > 0 sets a small receive buffer (a
// slow reader).
inline int connect_loopback(int port, int rcvbuf = 0) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (rcvbuf > 0) setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// Reads until the peer closes, until `until` appears `count` times, or 10 s pass. *reset (if
// given) is set when recv fails (ECONNRESET) instead of an orderly end.
inline std::string read_all(int fd, const std::string& until = "", int count = 1,
                            bool* reset = nullptr) {
  std::string got;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  char buf[65536];
  while (std::chrono::steady_clock::now() < end) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    const ssize_t k = recv(fd, buf, sizeof(buf), 0);
    if (k < 0 && reset) *reset = true;
    if (k <= 0) break;
    got.append(buf, static_cast<std::size_t>(k));
    if (!until.empty()) {
      int n = 0;
      for (std::size_t at = got.find(until); at != std::string::npos; at = got.find(until, at + 1))
        ++n;
      if (n >= count) break;
    }
  }
  return got;
}

struct HttpAnswer {
  std::string bytes;
  bool reset = false;  // refused, or recv failed instead of an orderly end
};

// One raw request; the whole answer (read until the server closes, at most 10 s).
inline HttpAnswer http_exchange(int port, const std::string& raw) {
  HttpAnswer a;
  const int fd = connect_loopback(port);
  if (fd < 0) {
    a.reset = true;
    return a;
  }
  send(fd, raw.data(), raw.size(), MSG_NOSIGNAL);
  a.bytes = read_all(fd, "", 1, &a.reset);
  close(fd);
  return a;
}
inline std::string http_request(int port, const std::string& raw) {
  return http_exchange(port, raw).bytes;
}

// Starts a program (argv[0] a path) with stdout and stderr to output_file; returns its pid.
inline pid_t spawn(const std::vector<std::string>& args, const std::string& output_file) {
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, output_file.c_str(),
                                   0x241 /*O_WRONLY|O_CREAT|O_TRUNC*/, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  pid_t pid = -1;
  posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return pid;
}

}  // namespace headloc::testing_servers
