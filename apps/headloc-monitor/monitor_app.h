// headloc-monitor: options and the testable run function (main() only parses and prints).
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "commission.h"
#include "headloc/io/v4l2.h"
#include "headloc/monitor/runner.h"

namespace headloc {

struct MonitorAppOptions {
  std::filesystem::path config;  // the monitor config (YAML), required
  std::filesystem::path replay;  // replay folder, or empty for cameras
  // A tool's replay made in memory (monitor-soak --family: a scenario family rendered as it
  // plays), instead of a folder: played exactly as --replay DIR (--replay-rate as given; with max,
  // the replay clock and --replay-reset-at). Its frames must carry recording times; the budget
  // defaults to memory_replay_period_ms. Not with replay or the cameras.
  std::function<std::unique_ptr<FrameSource>()> memory_replay;
  double memory_replay_period_ms = 1000.0 / 30.0;
  double replay_rate_fps = 0;  // 0 = max (every frame, as fast as possible)
  // --replay-rate max judges the time-based faults on the replay clock with this declared
  // per-frame processing time, ms (replay_clock.h); 0 = the replay's frame period.
  double replay_budget_ms = 0;
  // --replay-reset-at (rehearsal only; --replay with --replay-rate max): the operator's reset at
  // these replay frames (0 = the first), exactly as the Modbus reset coil (RunOptions).
  std::vector<std::uint64_t> replay_reset_frames;
  std::string left_device, right_device;  // /dev/videoN
  V4l2PairOptions cameras;                // format, size, rate, max skew
  bool learn_background = false;          // learn and write the config's background file
  CommissionOptions commission;           // the floor from the background, the hazard marker
  bool print_iso13855 = false;            // print the ISO 13855 derivation and exit
  bool print_coverage = false;            // print the coverage map's shares and check, and exit
  std::filesystem::path status_log;       // one JSON line per processed frame
  std::filesystem::path events;           // JSON-lines event log
  std::filesystem::path record;           // write the captured frames as a replay folder
  std::uint64_t max_frames = 0;           // 0 = no limit
  double metrics_period_s = 10;           // metrics event period, seconds
  std::string view = "none";              // live view: "none" or "window" (HighGUI)
  int view_port = -1;                     // MJPEG/metrics HTTP server port; -1 off, 0 any free
  std::string view_bind = "127.0.0.1";    // the HTTP server's IPv4 address
  bool view_allow_remote = false;         // a non-loopback view_bind needs it (and a token)
  std::string view_token;                 // the live view's token (--view-token)
  std::filesystem::path view_token_file;  // ... or a file holding it (--view-token-file)
  double view_fps = 15;                   // live view frames per second at most; 0 = every frame
  std::filesystem::path view_folder;      // write each live view picture there (<frame>.jpg)
  bool exit_on_camera_loss = false;       // a lost camera ends the run (exit 2) instead of
                                          // FAULT and reopening in the process
  // --setup: the setup page (setup.h) on the view server (view_port, or 8080 when -1); the server
  // stays up after a replay ends, until stop. Writes need setup_token (empty: a random one,
  // printed on stderr at start).
  bool setup = false;
  std::filesystem::path setup_dir;  // the page's files (empty: find_setup_files)
  std::string setup_token;          // the write token (tests); 16 to 256 of [A-Za-z0-9._~-]
  // Throws OptionError naming the option: exactly one source, both devices, and so on.
  void validate() const;
  // A replay (a folder or memory_replay), not cameras.
  bool is_replay() const { return !replay.empty() || static_cast<bool>(memory_replay); }
  // The view server's port: view_port, or 8080 for --setup without --view-port (-1: no server).
  int server_port() const { return view_port >= 0 || !setup ? view_port : 8080; }
};

// headloc-monitor's exit statuses (docs/monitor.md, --help).
inline constexpr int kExitOk = 0;
inline constexpr int kExitStartup = 1;       // bad input, config or start-up error: nothing ran
inline constexpr int kExitCameraLost = 2;    // a camera was lost with --exit-on-camera-loss
inline constexpr int kExitOutputFailed = 3;  // an output could not be written during the run
inline constexpr int kExitUnexpected = 4;    // any other error during the run

// What ended a run after it had started; the run loop published FAULT (and logged the event)
// before. exit_status() is kExitOutputFailed or kExitUnexpected.
class RunFailure : public std::runtime_error {
 public:
  RunFailure(int exit_status, const std::string& what)
      : std::runtime_error(what), exit_status_(exit_status) {}
  int exit_status() const { return exit_status_; }

 private:
  int exit_status_;
};

// Runs the monitor (or learns the background, or prints ISO 13855). Messages for the user go to
// out; returns the process exit status (kExitOk, or kExitCameraLost with exit_on_camera_loss).
// Before the run starts, bad input or a failed start-up throws (Error, or another std::exception
// such as std::filesystem::filesystem_error): exit status kExitStartup; nothing has run and no
// log has been emptied. Once it runs, an exception ends it as RunFailure. stop ends the run;
// metrics_request (SIGUSR1) asks for a metrics event now, relearn_request (SIGUSR2) a background
// re-learning (written to the config's background file).
int run_monitor_app(const MonitorAppOptions& options, std::ostream& out,
                    const std::atomic<bool>* stop = nullptr,
                    std::atomic<bool>* metrics_request = nullptr,
                    std::atomic<bool>* relearn_request = nullptr);

}  // namespace headloc
