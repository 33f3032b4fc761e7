// Attacks on the monitor's configuration and start-up, as a plant engineer's mistakes or an
// intruder's edits would make them: a flipped floor, no or a too short stop zone, a repeated key,
// an octal-looking number, deadlines out of bounds, a rig for another image size, a busy Modbus
// port, a symlink loop in a replay, an unwritable log. The program binary (HEADLOC_MONITOR_BIN) is
// run on each and must refuse to start with a message and the documented exit status (1), leaving
// the previous status log as it was; and with the correct floor a person at 0.89 m is STOP.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "../common/temp_dir.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/testing/synthetic_scene.h"
#include "test_servers.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using testing_servers::run_command;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "output: " << (text)

std::string binary() { return HEADLOC_MONITOR_BIN; }

using test::read_text;

// A folder with a 640x480 rig (floor 2 m under the camera, normal up), one grey replay pair and
// a valid config for it (stop zone 1.6 m >= ISO 13855's S of 1.52 m with the default times).
struct Cell {
  fs::path dir, rig, replay;
  std::string config_text;
  // Writes text as NAME.yml in the cell and returns the command line that runs it on the replay.
  std::string command(const std::string& name, const std::string& text,
                      const std::string& extra = "") const {
    const fs::path cfg = dir / (name + ".yml");
    std::ofstream(cfg) << text;
    return binary() + " --config " + cfg.string() + " --replay " + replay.string() + " " + extra;
  }
};

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return pos == std::string::npos ? text : text.replace(pos, from.size(), to);
}

const Cell& cell() {
  static const Cell made = [] {
    Cell c;
    c.dir = test::process_temp_dir("headloc_attack_config");
    Rig rig = make_rectified_rig({640, 480}, 480, {320, 240}, 0.12);
    rig.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
    c.rig = c.dir / "rig.yml";
    write_rig(rig, c.rig);
    rig.floor_plane = cv::Vec4d(0, 1, 0, -2.0);  // the same plane, its normal pointing down
    write_rig(rig, c.dir / "rig_flipped.yml");
    c.replay = c.dir / "replay";
    const cv::Mat img(480, 640, CV_8UC3, cv::Scalar::all(128));
    ReplayRecorder rec(c.replay);
    rec.write({img, img, 0, 0, "", 0, std::nullopt});
    c.config_text =
        std::string("rig: rig.yml\nskin_model: ") + HEADLOC_SOURCE_DIR +
        "/models/skin_default.yml\nhazard: [0, 0.5, 2.5]\nzones:\n"
        "  - {name: approach, kind: warning, distance_m: 2.6}\n"
        "  - {name: danger, kind: stop, distance_m: 1.6}\n"
        "faults: {frame_deadline_ms: 250, watchdog_ms: 500}\n"
        // the stop zone is partly out of the cameras' view (coverage.h): warned, not refused
        "coverage: {warn_only: true}\n";
    return c;
  }();
  return made;
}

TEST(AttackConfig, AFlippedFloorIsRefusedAtStartUp) {
  const Cell& c = cell();
  std::string out;
  // In the config.
  EXPECT_EQ(run_command(c.command("flipped", replace(c.config_text, "hazard:",
                                                     "floor_plane: [0, 1, 0, -2]\nhazard:")),
                        &out),
            1);
  EXPECT_CONTAINS(out, "headloc-monitor: error: ");
  EXPECT_CONTAINS(out, "flipped.yml: floor_plane = [0, 1, 0, -2]");
  EXPECT_CONTAINS(out, "towards the camera");
  // In the rig (the config has none).
  EXPECT_EQ(run_command(c.command("flipped_rig",
                                  replace(c.config_text, "rig: rig.yml", "rig: rig_flipped.yml")),
                        &out),
            1);
  EXPECT_CONTAINS(out, "rig_flipped.yml: floor_plane = [0, 1, 0, -2]");
  // In the rig, while the config overrides it with the right plane: the rig file is still wrong.
  EXPECT_EQ(
      run_command(c.command("flipped_rig_override",
                            replace(replace(c.config_text, "rig: rig.yml", "rig: rig_flipped.yml"),
                                    "hazard:", "floor_plane: [0, -1, 0, 2]\nhazard:")),
                  &out),
      1);
  EXPECT_CONTAINS(out, "rig_flipped.yml: floor_plane");
}

TEST(AttackConfig, NoStopZoneOrAShortOneIsRefusedAtStartUp) {
  const Cell& c = cell();
  std::string out;
  EXPECT_EQ(
      run_command(c.command("no_stop", replace(c.config_text, "kind: stop", "kind: slow")), &out),
      1);
  EXPECT_CONTAINS(out, "no_stop.yml: no stop zone");
  const std::string short_zone = replace(c.config_text, "distance_m: 1.6", "distance_m: 0.9");
  EXPECT_EQ(run_command(c.command("short_stop", short_zone), &out), 1);
  EXPECT_CONTAINS(out, "short_stop.yml: stop zone 'danger' reaches 0.900 m from the hazard");
  EXPECT_CONTAINS(out, "S = 1.522 m");
  // A box whose nearest side is 1.0 m from the hazard, though its corners are 2.2 m away.
  EXPECT_EQ(run_command(c.command("short_box", replace(c.config_text, "distance_m: 1.6",
                                                       "box: {x: [-1.0, 1.0], y: [-1.8, 1.8]}")),
                        &out),
            1);
  EXPECT_CONTAINS(out, "stop zone 'danger' reaches 1.000 m from the hazard (the nearest side");
  // No stop zone is refused even with allow_short_stop_zone.
  EXPECT_EQ(
      run_command(c.command("no_stop_allowed", replace(c.config_text, "kind: stop", "kind: slow") +
                                                   "allow_short_stop_zone: true\n"),
                  &out),
      1);
  EXPECT_CONTAINS(out, "no stop zone");
}

TEST(AttackConfig, ARepeatedKeyAnOctalNumberAndDeadlinesOutOfBoundsAreRefused) {
  const Cell& c = cell();
  std::string out;
  // A second zones list with a smaller stop zone was ignored: the first one was used.
  EXPECT_EQ(run_command(c.command("twice", c.config_text + "zones:\n  - {name: danger, kind: stop, "
                                                           "distance_m: 0.3}\n"),
                        &out),
            1);
  EXPECT_CONTAINS(out, "twice.yml: duplicate key 'zones' (line 9");
  // port: 01502 was port 834.
  EXPECT_EQ(
      run_command(c.command("octal", c.config_text + "outputs: {modbus: {port: 01502}}\n"), &out),
      1);
  EXPECT_CONTAINS(out, "outputs.modbus.port = 01502");
  EXPECT_CONTAINS(out, "leading zero");
  EXPECT_EQ(run_command(c.command("deadline", replace(c.config_text, "frame_deadline_ms: 250",
                                                      "frame_deadline_ms: 6000")),
                        &out),
            1);
  EXPECT_CONTAINS(out, "faults.frame_deadline_ms = 6000");
  EXPECT_EQ(run_command(c.command("watchdog",
                                  replace(c.config_text, "watchdog_ms: 500", "watchdog_ms: 100")),
                        &out),
            1);
  EXPECT_CONTAINS(out, "faults.watchdog_ms = 100: expected at least faults.frame_deadline_ms");
}

TEST(AttackConfig, ARigForAnotherImageSizeIsRefusedAtStartUpNotFaultedPerFrame) {
  const Cell& c = cell();
  const fs::path small = c.dir / "replay_320";
  if (!fs::exists(small)) {
    const cv::Mat img(240, 320, CV_8UC3, cv::Scalar::all(128));
    ReplayRecorder rec(small);
    rec.write({img, img, 0, 0, "", 0, std::nullopt});
  }
  std::ofstream(c.dir / "size.yml") << c.config_text;
  std::string out;
  const fs::path status = c.dir / "size_status.jsonl";
  EXPECT_EQ(run_command(binary() + " --config " + (c.dir / "size.yml").string() + " --replay " +
                            small.string() + " --status-log " + status.string(),
                        &out),
            1);
  EXPECT_CONTAINS(out,
                  "0000_left.png: is 320x240, but the rig " + c.rig.string() + " is for 640x480");
  EXPECT_FALSE(fs::exists(status)) << "nothing ran";
  // Cameras: the size they would be opened at, before any device is touched.
  EXPECT_EQ(run_command(binary() + " --config " + (c.dir / "size.yml").string() +
                            " --left-device /dev/video97 --right-device /dev/video98 --width 320 "
                            "--height 240",
                        &out),
            1);
  EXPECT_CONTAINS(out,
                  "--width 320 --height 240: the rig " + c.rig.string() + " is for 640x480 images");
}

// A listener on 127.0.0.1 (port chosen by the kernel), so that the monitor's Modbus server cannot
// bind there.
struct BusyPort {
  int fd = -1, port = 0;
  BusyPort() {
    fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 || ::listen(fd, 1) != 0) return;
    socklen_t len = sizeof(a);
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    port = ntohs(a.sin_port);
  }
  ~BusyPort() { ::close(fd); }
};

TEST(AttackConfig, AStartUpFailureLeavesThePreviousStatusLogAsItWas) {
  const Cell& c = cell();
  const BusyPort busy;
  ASSERT_GT(busy.port, 0);
  const fs::path status = c.dir / "kept_status.jsonl";
  const std::string previous =
      "{\"frame\": \"0041\", \"state\": \"STOP\", \"nearest_m\": 0.8, \"faults\": []}\n";
  std::ofstream(status) << previous;
  std::string out;
  EXPECT_EQ(run_command(c.command("busy",
                                  c.config_text + "outputs: {modbus: {port: " +
                                      std::to_string(busy.port) + "}}\n",
                                  "--status-log " + status.string()),
                        &out),
            1);
  EXPECT_CONTAINS(out, "headloc-monitor: error: ");
  EXPECT_EQ(read_text(status), previous) << out;
}

TEST(AttackConfig, AnUnwritableLogStopsTheStartUp) {
  const Cell& c = cell();
  std::ofstream(c.dir / "logs.yml") << c.config_text;
  const std::string run =
      binary() + " --config " + (c.dir / "logs.yml").string() + " --replay " + c.replay.string();
  const fs::path status = c.dir / "logs_status.jsonl";
  const std::string previous = "{\"frame\": \"0007\", \"state\": \"CLEAR\"}\n";
  std::ofstream(status) << previous;
  std::string out;
  EXPECT_EQ(run_command(run + " --events /dev/full --status-log " + status.string(), &out), 1);
  EXPECT_CONTAINS(out, "/dev/full: cannot be written (--events): No space left on device");
  EXPECT_EQ(read_text(status), previous);
  EXPECT_EQ(run_command(run + " --status-log /dev/full", &out), 1);
  EXPECT_CONTAINS(out, "/dev/full: cannot be written (--status-log)");
  EXPECT_EQ(run_command(run + " --events " + (c.dir / "no/such/dir/events.jsonl").string(), &out),
            1);
  EXPECT_CONTAINS(out, "events.jsonl: cannot be opened for writing (--events)");
  // The check leaves a log file as it was.
  const fs::path events = c.dir / "logs_events.jsonl";
  std::ofstream(events) << "{\"t\": 0, \"event\": \"start\"}\n";
  EXPECT_EQ(run_command(run + " --events " + events.string() + " --max-frames 1", &out), 0) << out;
  EXPECT_EQ(read_text(events).rfind("{\"t\": 0, \"event\": \"start\"}\n{", 0), 0u)
      << read_text(events);
}

// A log that stops being writable during the run (here the file size limit: with SIGXFSZ ignored,
// a write past `ulimit -f` fails with EFBIG, as on a full disk) ends the run with exit status 3
// after FAULT was published; it used to be ignored (the run went on and exited 0).
TEST(AttackConfig, ALogThatFailsDuringTheRunEndsItWithExitStatusThree) {
  const Cell& c = cell();
  const fs::path replay = c.dir / "long_replay";
  if (!fs::exists(replay)) {
    ReplayRecorder rec(replay);
    cv::RNG rng(7);
    for (int i = 0; i < 40; ++i) {
      cv::Mat img(480, 640, CV_8UC3);
      rng.fill(img, cv::RNG::UNIFORM, 0, 255);
      rec.write({img, img, 0, 0, "", static_cast<std::uint64_t>(i), std::nullopt});
    }
  }
  std::ofstream(c.dir / "grow.yml") << c.config_text;
  const fs::path status = c.dir / "grow_status.jsonl";
  fs::remove(status);
  // /bin/sh: ulimit -f counts 512-byte blocks in dash, 1024-byte ones in bash: either way the
  // probe at start-up fits and the 40 status lines do not.
  std::string out;
  const int code = run_command("sh -c 'trap \"\" XFSZ; ulimit -f 1; exec " + binary() +
                                   " --config " + (c.dir / "grow.yml").string() + " --replay " +
                                   replay.string() + " --status-log " + status.string() + "'",
                               &out);
  EXPECT_EQ(code, 3) << out;
  EXPECT_CONTAINS(out, "grow_status.jsonl: cannot be written");
  EXPECT_LE(fs::file_size(status), 1024u);
}

// A symlink loop in frames/ made std::filesystem throw a filesystem_error, which is not a
// headloc::Error: it escaped main and aborted the program (exit 134, no message).
TEST(AttackConfig, ASymlinkLoopInTheReplayGivesAMessageAndExitStatusOne) {
  const Cell& c = cell();
  const fs::path loop = c.dir / "replay_loop";
  fs::remove_all(loop);
  fs::copy(c.replay, loop, fs::copy_options::recursive);
  fs::create_symlink("0001_left.png", loop / "frames" / "0001_left.png");
  std::ofstream(c.dir / "loop.yml") << c.config_text;
  std::string out;
  EXPECT_EQ(run_command(binary() + " --config " + (c.dir / "loop.yml").string() + " --replay " +
                            loop.string(),
                        &out),
            1);
  EXPECT_CONTAINS(out, "headloc-monitor: error: ");
  EXPECT_CONTAINS(out, "0001_left.png");
}

TEST(AttackConfig, TheHelpListsTheExitStatuses) {
  std::string out;
  EXPECT_EQ(run_command(binary() + " --help", &out), 0);
  EXPECT_CONTAINS(out, "exit status: 0 ok; 1 bad input, config or start-up error");
  EXPECT_CONTAINS(out, "3 an output (status log, event log) could not be written");
  EXPECT_CONTAINS(out, "4 any other error during the run");
}

// End to end through the real pipeline, as the attack was made: the walk-in's geometry (hazard at
// a standing head, person 0.2 m to the side), the person at 0.89 m from the hazard, the stop zone
// 0.9 m (shorter than S: allowed here, with the warning and the event), the background learned
// from the empty cell. With the floor's normal pointing down this was SLOW (presence found
// nobody); that config is refused now, and with the correct floor every frame is STOP.
TEST(AttackConfig, APersonAt089mIsStopWithTheCorrectFloor) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP()
      << "rendering and the real pipeline take minutes under ASan: the Release pass runs it";
#endif
  const Cell& base = cell();
  const fs::path dir = base.dir / "walkin";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const SyntheticTextures tex =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  SyntheticSceneOptions o;
  o.threads = 2;
  const cv::Point2d hazard_floor(0.3, 2.2);  // as monitor-make-walkin
  SyntheticBox robot;
  robot.floor_xy_m = {hazard_floor.x + 1.1, hazard_floor.y + 0.4};
  robot.size_m = {0.6, 0.6, 1.0};
  o.boxes = {robot};
  SyntheticPerson at_hazard;
  at_hazard.floor_xy_m = hazard_floor;
  o.people = {at_hazard};
  const SyntheticScene hz = render_scene(o, tex);
  const cv::Vec3d hazard = hz.heads[0].center_left;
  constexpr int kEmpty = 3, kFrames = 4;
  constexpr double kDistanceM = 0.89;
  Rig rig;
  for (const bool empty : {true, false}) {
    ReplayRecorder rec(dir / (empty ? "empty" : "person"), ".jpg");
    for (int i = 0; i < (empty ? kEmpty : kFrames); ++i) {
      SyntheticPerson p;
      p.floor_xy_m = {hazard_floor.x - 0.2,
                      hazard_floor.y + std::sqrt(kDistanceM * kDistanceM - 0.04)};
      p.face_index = 1;
      o.people = {p};
      if (empty) o.people.clear();
      o.seed = 1000 + static_cast<std::uint64_t>(i) + (empty ? 100 : 0);
      const SyntheticScene sc = render_scene(o, tex);
      rig = sc.rig;
      if (!empty) {
        ASSERT_TRUE(sc.heads[0].in_image);
      }
      const std::int64_t t = 1000000000LL + i * 33333333LL;
      rec.write({sc.left, sc.right, t, t + 1000000, "", 0, std::nullopt});
    }
  }
  ASSERT_TRUE(rig.floor_plane && (*rig.floor_plane)[3] > 0) << "the renderer's floor is up";
  write_rig(rig, dir / "rig.yml");
  std::ostringstream cfg;
  cfg << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR << "/models/skin_workcell.yml\n"
      << "background: background.yml\nhazard: [" << hazard[0] << ", " << hazard[1] << ", "
      << hazard[2] << "]\nzones:\n"
      << "  - {name: approach, kind: warning, distance_m: 2.5}\n"
      << "  - {name: near, kind: slow, distance_m: 1.6}\n"
      << "  - {name: danger, kind: stop, distance_m: 0.9}\n"
      // hold 0: the start-up FAULT (held for hold_time_s) ends at the first frame, so every
      // frame shows its own demand
      << "hold_time_s: 0\nrestart_interlock: false\npresence: {learn_frames: " << kEmpty
      << "}\nfaults: {max_processing_ms: 5000, frame_deadline_ms: 5000, watchdog_ms: 5000}\n"
      << "coverage: {warn_only: true}\n";  // the stop zone is partly out of view (coverage.h)
  const std::string text = cfg.str();
  const cv::Vec4d& f = *rig.floor_plane;
  std::ostringstream flipped;
  flipped << "floor_plane: [" << -f[0] << ", " << -f[1] << ", " << -f[2] << ", " << -f[3] << "]\n";
  std::ofstream(dir / "short.yml") << text;
  std::ofstream(dir / "flipped.yml") << text << "allow_short_stop_zone: true\n" << flipped.str();
  std::ofstream(dir / "cell.yml") << text << "allow_short_stop_zone: true\n";
  const std::string run = binary() + " --config " + dir.string();
  std::string out;
  EXPECT_EQ(run_command(run + "/short.yml --replay " + (dir / "person").string(), &out), 1);
  EXPECT_CONTAINS(out, "stop zone 'danger' reaches 0.900 m");
  EXPECT_EQ(run_command(run + "/flipped.yml --replay " + (dir / "person").string(), &out), 1);
  EXPECT_CONTAINS(out, "flipped.yml: floor_plane = [");
  ASSERT_EQ(
      run_command(run + "/cell.yml --replay " + (dir / "empty").string() + " --learn-background",
                  &out),
      0)
      << out;
  const fs::path status = dir / "status.jsonl", events = dir / "events.jsonl";
  ASSERT_EQ(run_command(run + "/cell.yml --replay " + (dir / "person").string() + " --status-log " +
                            status.string() + " --events " + events.string(),
                        &out),
            0)
      << out;
  EXPECT_CONTAINS(
      out, "WARNING: " + (dir / "cell.yml").string() + ": stop zone 'danger' reaches 0.900 m");
  EXPECT_CONTAINS(out, "running anyway because the config sets allow_short_stop_zone: true");
  EXPECT_CONTAINS(read_text(events), "\"event\": \"short_stop_zone\", \"zone\": \"danger\"");
  std::ifstream in(status);
  int lines = 0;
  for (std::string l; std::getline(in, l); ++lines) EXPECT_CONTAINS(l, "\"state\": \"STOP\"");
  EXPECT_EQ(lines, kFrames);
}

}  // namespace
}  // namespace headloc
