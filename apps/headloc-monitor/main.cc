// headloc-monitor: the workcell safety monitor (docs/monitor.md).
#include <malloc.h>
#include <pthread.h>
#include <signal.h>

#include <atomic>
#include <iostream>
#include <thread>

#include "common/cli.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "monitor_app.h"

namespace {

constexpr const char* kUsage =
    "headloc-monitor --config C (--replay DIR [--replay-rate FPS|max] [--replay-budget-ms MS] "
    "[--replay-reset-at FRAME ...] | "
    "--left-device /dev/videoN "
    "--right-device /dev/videoM) [--learn-background] [--status-log F] [--events F] "
    "[--record DIR] [--print-iso13855] [--print-coverage [--coverage-picture F]] [--view window] "
    "[--view-port N [--view-bind ADDR "
    "--view-allow-remote --view-token-file F]] "
    "[--view-fps 15] "
    "[--setup [--setup-dir DIR]] "
    "[--exit-on-camera-loss]\n"
    "signals: SIGINT/SIGTERM stop cleanly; SIGUSR1 writes a metrics event now;\n"
    "  SIGUSR2 re-learns the background of the empty cell (FAULT while it learns)";

// The monitor's exit statuses (docs/architecture.md, "Exit status"), printed by --help.
headloc::app::Program monitor_program() {
  using namespace headloc;
  return {
      "headloc-monitor",
      kUsage,
      {{kExitOk, "ok"},
       {kExitStartup, "bad input, config or start-up error (nothing ran)"},
       {kExitCameraLost, "camera lost with --exit-on-camera-loss"},
       {kExitOutputFailed, "an output (status log, event log) could not be written during the run"},
       {kExitUnexpected, "any other error during the run (3 and 4: FAULT was published first)"}},
      {}};
}

headloc::PixelFormat parse_format(const std::string& s) {
  if (s == "mjpeg") return headloc::PixelFormat::kMjpeg;
  if (s == "yuyv") return headloc::PixelFormat::kYuyv;
  throw headloc::OptionError("--format = " + s + ": expected mjpeg or yuyv");
}

// Parses the options and runs the monitor; stop and metrics_request are set by the signal thread.
int run(int argc, char** argv, const std::atomic<bool>* stop, std::atomic<bool>* metrics_request,
        std::atomic<bool>* relearn_request) {
  namespace po = boost::program_options;
  using namespace headloc;
  MonitorAppOptions o;
  std::string rate = "max", format = "mjpeg";
  po::options_description desc("headloc-monitor options");
  desc.add_options()("config", po::value<std::string>(), "monitor config (YAML; required)")(
      "print-config-keys",
      "print every config key (type, accepted values, default, meaning) as docs/monitor.md's "
      "Markdown table and exit")("replay", po::value<std::string>(),
                                 "replay folder (frames/NNNN_left.png ...)")(
      "replay-rate", po::value<std::string>(&rate)->default_value("max"),
      "replay frame rate: FPS (like a live camera: late frames are dropped) or max")(
      "replay-budget-ms", po::value<double>(&o.replay_budget_ms)->default_value(0),
      "with --replay-rate max: the declared processing time of a frame, ms, against which the "
      "time-based faults are judged on the replay's clock (0: the replay's frame period)")(
      "replay-reset-at", po::value<std::vector<std::uint64_t>>(&o.replay_reset_frames),
      "rehearsal only, with --replay-rate max (repeatable): the operator's reset before replay "
      "frame N (0 = the first), exactly as the Modbus reset coil; refused with cameras")(
      "left-device", po::value<std::string>(&o.left_device), "left camera, /dev/videoN")(
      "right-device", po::value<std::string>(&o.right_device), "right camera, /dev/videoM")(
      "width", po::value<int>(&o.cameras.camera.width)->default_value(640), "camera width, px")(
      "height", po::value<int>(&o.cameras.camera.height)->default_value(480), "camera height, px")(
      "fps", po::value<double>(&o.cameras.camera.fps)->default_value(30), "camera frame rate")(
      "format", po::value<std::string>(&format)->default_value("mjpeg"), "mjpeg or yuyv")(
      "max-skew-ms", po::value<double>(&o.cameras.max_skew_ms)->default_value(10),
      "largest left/right capture time difference of a pair, ms")(
      "learn-background", po::bool_switch(&o.learn_background),
      "learn the empty cell's background depth and write the config's background file; also "
      "fits the floor to it (written into a rig without one)")(
      "write-floor", po::bool_switch(&o.commission.write_floor),
      "with --learn-background: write the fitted floor into the rig even if it has one "
      "(rig.yml.bak kept)")("floor-picture", po::value<std::string>(),
                            "with --learn-background: PNG of the left image with the fitted "
                            "floor's grid")(
      "background-picture", po::value<std::string>(),
      "with --learn-background: PNG of the last learned left image beside the learned "
      "background disparity in colour")(
      "coverage-picture", po::value<std::string>(),
      "with --learn-background or --print-coverage: PNG of the bird's-eye coverage map (floor "
      "cells seen by both cameras at 0.3, 1.0, 1.8 m, zones, hazard)")(
      "print-coverage", po::bool_switch(&o.print_coverage),
      "print what the cameras see of each zone (from the rig, the floor and the learned "
      "background) and the start-up check's verdict, and exit")(
      "locate-hazard-marker", po::value<int>(&o.commission.locate_hazard_marker),
      "find ArUco marker ID at the robot base in both views and write its centre as the "
      "config's hazard (CONFIG.bak kept), then exit")(
      "marker-dictionary",
      po::value<std::string>(&o.commission.marker_dictionary)->default_value("4x4_50"),
      "the marker's ArUco dictionary (4x4_50, 5x5_100, ..., original)")(
      "marker-size", po::value<double>(&o.commission.marker_side_m)->default_value(0),
      "the printed marker's side, metres (checked against the measured one; 0: unchecked)")(
      "marker-frames", po::value<int>(&o.commission.marker_frames)->default_value(10),
      "frames whose marker locations are averaged")("status-log", po::value<std::string>(),
                                                    "one JSON line per processed frame")(
      "events", po::value<std::string>(), "JSON-lines event log (appended)")(
      "record", po::value<std::string>(), "record the captured frames as a replay folder")(
      "max-frames", po::value<std::uint64_t>(&o.max_frames)->default_value(0),
      "stop after N processed frames (0 = no limit)")(
      "metrics-period", po::value<double>(&o.metrics_period_s)->default_value(10),
      "seconds between metrics events")("print-iso13855", po::bool_switch(&o.print_iso13855),
                                        "print the ISO 13855 minimum distance derivation and exit")(
      "view", po::value<std::string>(&o.view)->default_value("none"),
      "live view: none, or window (an OpenCV window; needs a display)")(
      "view-port", po::value<int>(&o.view_port)->default_value(-1),
      "serve the live view (MJPEG) and /metrics over HTTP on this port (0: any free port; "
      "-1: off)")("view-bind", po::value<std::string>(&o.view_bind)->default_value("127.0.0.1"),
                  "the HTTP server's IPv4 address (127.0.0.1: this machine only; any other "
                  "needs --view-allow-remote and a token)")(
      "view-allow-remote", po::bool_switch(&o.view_allow_remote),
      "allow a --view-bind that is not loopback (the camera picture on the network)")(
      "view-token", po::value<std::string>(&o.view_token),
      "the live view's token: every request needs ?token=T or 'Authorization: Bearer T' "
      "(16 to 256 of A-Z a-z 0-9 . _ ~ -; visible in the process list: prefer "
      "--view-token-file)")("view-token-file", po::value<std::string>(),
                            "a file whose first line is the live view's token")(
      "view-folder", po::value<std::string>(),
      "write each live view picture (zones, people, presence footprints, state) as "
      "DIR/<frame>.jpg; with --view-fps 0 every frame (one handed over while the last is still "
      "being written is skipped: the names tell)")(
      "view-fps", po::value<double>(&o.view_fps)->default_value(15),
      "live view frames per second at most (0: every frame)")(
      "setup", po::bool_switch(&o.setup),
      "serve the setup page on the view server (/setup/; --view-port, default 8080): the "
      "image, the bird's-eye map, zones dragged and saved into the config (with the write token "
      "printed on stderr); stays up after a replay ends, until SIGINT/SIGTERM")(
      "setup-dir", po::value<std::string>(),
      "the setup page's files (default: share/headloc/setup beside the program's folder)")(
      "exit-on-camera-loss", po::bool_switch(&o.exit_on_camera_loss),
      "end with exit status 2 when a camera is lost (for a service manager's restart) instead "
      "of FAULT and reopening it in the process");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, monitor_program())) return 0;
  if (vm.count("print-config-keys")) {
    std::cout << monitor_config_keys_markdown();
    return kExitOk;
  }
  if (!vm.count("config")) throw OptionError("--config is required (see --help)");
  o.config = vm["config"].as<std::string>();
  if (vm.count("replay")) o.replay = vm["replay"].as<std::string>();
  if (vm.count("status-log")) o.status_log = vm["status-log"].as<std::string>();
  if (vm.count("events")) o.events = vm["events"].as<std::string>();
  if (vm.count("record")) o.record = vm["record"].as<std::string>();
  if (vm.count("floor-picture")) o.commission.floor_picture = vm["floor-picture"].as<std::string>();
  if (vm.count("background-picture"))
    o.commission.background_picture = vm["background-picture"].as<std::string>();
  if (vm.count("coverage-picture"))
    o.commission.coverage_picture = vm["coverage-picture"].as<std::string>();
  if (vm.count("view-token-file")) o.view_token_file = vm["view-token-file"].as<std::string>();
  if (vm.count("view-folder")) o.view_folder = vm["view-folder"].as<std::string>();
  if (vm.count("setup-dir")) o.setup_dir = vm["setup-dir"].as<std::string>();
  o.replay_rate_fps = parse_replay_rate(rate);
  o.cameras.camera.format = parse_format(format);
  return run_monitor_app(o, std::cout, stop, metrics_request, relearn_request);
}

// The frames' images and disparities (1.2 MB at 640x480 as floats, 4 MB at 1280x800) are larger
// than glibc's threshold for serving an allocation by its own mapping: each was mapped, faulted
// in page by page and unmapped again on every frame, by every thread, a fifth to two fifths of
// the processing time at 1280x800 (docs/monitor.md, "A real camera"). With the threshold at its
// largest (32 MB) and freed memory kept in the heap up to 256 MB, the pages are faulted once and
// reused; the resident memory stays what the largest frame needs. glibc only (a no-op elsewhere).
void keep_frame_buffers_in_heap() {
#ifdef M_MMAP_THRESHOLD
  mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
  mallopt(M_TRIM_THRESHOLD, 256 * 1024 * 1024);
#endif
}

}  // namespace

int main(int argc, char** argv) {
  keep_frame_buffers_in_heap();
  // SIGINT/SIGTERM/SIGUSR1 are taken by a thread with sigwait (no global flag): blocked here,
  // before any thread starts, so that every thread inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGUSR1);
  sigaddset(&signals, SIGUSR2);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  std::atomic<bool> stop{false};
  std::atomic<bool> metrics_request{false};
  std::atomic<bool> relearn_request{false};
  std::thread signal_thread([&] {
    while (true) {
      int sig = 0;
      if (sigwait(&signals, &sig) != 0) continue;
      if (sig == SIGUSR1) {
        metrics_request = true;  // the run loop writes a metrics event at its next step
        continue;
      }
      if (sig == SIGUSR2) {
        relearn_request = true;  // the run loop re-learns the background (source "signal")
        continue;
      }
      stop = true;
      return;
    }
  });
  signal_thread.detach();  // lives until the process ends; it only sets the two flags

  // Every exception is caught (docs/architecture.md, "Exit status"): before the run, Error or not
  // (a symlink loop in a replay's frames/ is a std::filesystem::filesystem_error), it is status 1
  // and nothing ran; a RunFailure ended a started run after FAULT was published.
  return headloc::app::run_main_with_failure<headloc::RunFailure>(
      "headloc-monitor", headloc::kExitStartup, "FAULT was published",
      [&] { return run(argc, argv, &stop, &metrics_request, &relearn_request); });
}
