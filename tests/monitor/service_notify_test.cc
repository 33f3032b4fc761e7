// systemd notifications (service_notify.h) through a real unix datagram socket named in
// NOTIFY_SOCKET, as systemd sets it for a Type=notify unit; and WATCHDOG=1 from the run loop's
// watchdog only while the steps are on time.
#include "headloc/monitor/service_notify.h"

#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <thread>

#include "headloc/monitor/watchdog.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;

// A datagram socket bound to a temporary path, set in NOTIFY_SOCKET (and WATCHDOG_USEC for this
// process) while it lives.
class NotifySocket {
 public:
  explicit NotifySocket(int watchdog_usec) {
    path_ = (std::filesystem::temp_directory_path() /
             ("headloc_notify_" + std::to_string(::getpid()) + ".sock"))
                .string();
    ::unlink(path_.c_str());
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    path_.copy(addr.sun_path, sizeof(addr.sun_path) - 1);
    ok_ = fd_ >= 0 && ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
    ::setenv("NOTIFY_SOCKET", path_.c_str(), 1);
    ::setenv("WATCHDOG_USEC", std::to_string(watchdog_usec).c_str(), 1);
    ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
  }
  ~NotifySocket() {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::unsetenv("WATCHDOG_PID");
    if (fd_ >= 0) ::close(fd_);
    ::unlink(path_.c_str());
  }
  bool ok() const { return ok_; }
  // The next datagram within timeout.
  std::optional<std::string> receive(std::chrono::milliseconds timeout) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return std::nullopt;
    char buf[512];
    const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
    if (n < 0) return std::nullopt;
    return std::string(buf, static_cast<std::size_t>(n));
  }
  void drain() {
    while (receive(0ms)) {
    }
  }

 private:
  std::string path_;
  int fd_ = -1;
  bool ok_ = false;
};

TEST(ServiceNotifier, WithoutNotifySocketNothingIsSent) {
  ::unsetenv("NOTIFY_SOCKET");
  ServiceNotifier n;
  EXPECT_FALSE(n.enabled());
  EXPECT_EQ(n.watchdog_interval().count(), 0);
  n.ready("x");  // no effect, no error
  n.watchdog();
}

TEST(ServiceNotifier, ReadyWatchdogAndStoppingReachTheSocket) {
  NotifySocket socket(300000);
  ASSERT_TRUE(socket.ok());
  ServiceNotifier n;
  ASSERT_TRUE(n.enabled());
  EXPECT_EQ(n.watchdog_interval(), 300000us);
  EXPECT_EQ(n.min_period(), 100000us);
  n.ready("monitoring replay x");
  EXPECT_EQ(socket.receive(5s), "READY=1\nSTATUS=monitoring replay x");
  n.watchdog();
  n.watchdog();  // within min_period: not sent again
  EXPECT_EQ(socket.receive(5s), "WATCHDOG=1");
  n.stopping();
  EXPECT_EQ(socket.receive(5s), "STOPPING=1");
}

TEST(ServiceNotifier, TheMonitorsWatchdogFeedsSystemdOnlyWhileTheStepsAreOnTime) {
  NotifySocket socket(60000);  // min_period 20 ms
  ASSERT_TRUE(socket.ok());
  ServiceNotifier n;
  std::atomic<bool> tripped{false};
  Watchdog::Hooks h;
  h.healthy = [&] { n.watchdog(); };
  h.tripped = [&](const Fault&, std::uint64_t) { tripped = true; };
  h.step = [](const Fault&, std::chrono::microseconds) { return true; };
  Watchdog w(100, "watchdog_ms", h);
  w.start();
  // Steps on time (a kick every 5 ms): WATCHDOG=1 keeps coming.
  int received = 0;
  const auto until = std::chrono::steady_clock::now() + 20s;
  while (received < 3 && std::chrono::steady_clock::now() < until) {
    w.kick();
    if (socket.receive(5ms) == std::optional<std::string>("WATCHDOG=1")) ++received;
  }
  EXPECT_EQ(received, 3);
  // The pipeline hangs (no kick): the watchdog trips and WATCHDOG=1 stops.
  const auto trip_until = std::chrono::steady_clock::now() + 20s;
  while (!tripped && std::chrono::steady_clock::now() < trip_until)
    std::this_thread::sleep_for(1ms);
  ASSERT_TRUE(tripped);
  socket.drain();
  EXPECT_FALSE(socket.receive(300ms)) << "WATCHDOG=1 sent while the pipeline was silent";
  w.stop();
}

}  // namespace
}  // namespace headloc
