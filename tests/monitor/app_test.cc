// headloc-monitor as users run it: the binary on bad input (messages, exit status), and
// run_monitor_app end to end on a rendered replay through the real pipeline.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "../common/temp_dir.h"
#include "head_perception.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/testing/synthetic_scene.h"
#include "monitor_app.h"
#include "test_servers.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using testing_servers::run_command;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "output: " << (text)

constexpr int kFrames = 6, kBlack = 3;

struct Cell {
  fs::path dir;
  fs::path config;
};

// A rendered 640x480 replay (a person 2 m from the hazard, the right camera black on one frame)
// and a config for it.
const Cell& cell() {
  static const Cell made = [] {
    Cell c;
    c.dir = test::process_temp_dir("headloc_app");
    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
    SyntheticSceneOptions o;
    o.threads = 2;
    SyntheticPerson p;
    p.floor_xy_m = {0.0, 3.0};
    o.people = {p};
    ReplayRecorder rec(c.dir / "replay");
    Rig rig;
    for (int i = 0; i < kFrames; ++i) {
      o.seed = static_cast<std::uint64_t>(i) + 1;
      const SyntheticScene s = render_scene(o, tex);
      rig = s.rig;
      StereoFrame f{s.left,
                    i == kBlack ? cv::Mat::zeros(s.right.size(), CV_8UC3) : s.right,
                    i * 33333333LL,
                    i * 33333333LL,
                    "",
                    0,
                    std::nullopt};
      rec.write(f);
    }
    write_rig(rig, c.dir / "rig.yml");
    c.config = c.dir / "cell.yml";
    std::ofstream(c.config) << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                            << "/models/skin_default.yml\nhazard: [0, 0.5, 2.5]\nzones:\n"
                               "  - {name: approach, kind: warning, distance_m: 2.6}\n"
                               "  - {name: danger, kind: stop, distance_m: 1.6}\n"
                               "faults: {max_processing_ms: 5000, frame_deadline_ms: 5000, "
                               "watchdog_ms: 5000}\n"
                               // 23% of the stop zone out of view (coverage.h): warned only
                               "coverage: {warn_only: true}\n";
    return c;
  }();
  return made;
}

// A config and rig without frames, for the tests of bad input (no rendering).
const Cell& config_only() {
  static const Cell made = [] {
    Cell c;
    c.dir = test::process_temp_dir("headloc_app_cfg");
    fs::create_directories(c.dir / "replay" / "frames");
    Rig rig = make_rectified_rig({640, 480}, 480, {320, 240}, 0.12);
    rig.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
    write_rig(rig, c.dir / "rig.yml");
    const cv::Mat img(480, 640, CV_8UC3, cv::Scalar::all(128));
    ReplayRecorder rec(c.dir / "replay");
    rec.write({img, img, 0, 0, "", 0, std::nullopt});
    c.config = c.dir / "cell.yml";
    std::ofstream(c.config) << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                            << "/models/skin_default.yml\nhazard: [0, 0.5, 2.5]\nzones:\n"
                               "  - {name: danger, kind: stop, distance_m: 1.6}\n"
                               "coverage: {warn_only: true}\n";  // partly out of view
    return c;
  }();
  return made;
}

std::string binary() { return HEADLOC_MONITOR_BIN; }

TEST(MonitorApp, RunsTheRealPipelineOnAReplayAndFaultsOnTheBlackFrame) {
  const Cell& c = cell();
  MonitorAppOptions o;
  o.config = c.config;
  o.replay = c.dir / "replay";
  o.status_log = c.dir / "status.jsonl";
  o.events = c.dir / "events.jsonl";
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), 0) << out.str();
  EXPECT_CONTAINS(out.str(), "frames 6 (end of replay)");
  EXPECT_CONTAINS(out.str(), "presence without a face is off");
  std::ifstream in(o.status_log);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(kFrames));
  EXPECT_CONTAINS(lines[kBlack], "\"frame\": \"0003\", \"state\": \"FAULT\"");
  EXPECT_CONTAINS(lines[kBlack], "right_black");
  for (int i = 0; i < kFrames; ++i)
    if (i != kBlack) {
      EXPECT_EQ(lines[i].find("right_black"), std::string::npos) << lines[i];
    }
}

TEST(MonitorApp, LearnsTheBackgroundAndRecordsAReplay) {
  const Cell& c = cell();
  const fs::path cfg = c.dir / "learn.yml";
  {
    std::ifstream in(c.config);
    std::stringstream ss;
    ss << in.rdbuf() << "background: learned.yml\npresence: {learn_frames: 2}\n";
    std::ofstream(cfg) << ss.str();
  }
  MonitorAppOptions o;
  o.config = cfg;
  o.replay = c.dir / "replay";
  o.learn_background = true;
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), 0);
  EXPECT_CONTAINS(out.str(), "background learned from 2 frames");
  EXPECT_TRUE(fs::exists(c.dir / "learned.yml"));
  o.learn_background = false;
  o.record = c.dir / "recorded";
  o.max_frames = 3;
  ASSERT_EQ(run_monitor_app(o, out), 0);
  // The recording is a replay folder again (the capture thread may have read one frame ahead).
  EXPECT_GE(list_replay(o.record).size(), 3u);
  EXPECT_TRUE(fs::exists(o.record / "rig.yml"));
}

TEST(MonitorApp, PrintsTheIso13855Derivation) {
  std::string out;
  ASSERT_EQ(
      run_command(binary() + " --config " + cell().config.string() + " --print-iso13855", &out), 0)
      << out;
  EXPECT_CONTAINS(out, "S = K * T + C");
  EXPECT_CONTAINS(out, "stop zone 'danger'");
}

TEST(MonitorApp, BadInputGivesClearMessagesAndANonZeroExit) {
  const Cell& c = config_only();
  std::string out;
  EXPECT_EQ(run_command(binary() + " --config " + c.config.string() +
                            " --left-device /dev/video97 --right-device /dev/video98",
                        &out),
            1);
  EXPECT_CONTAINS(out, "headloc-monitor: error: /dev/video97: no such video device");
  EXPECT_CONTAINS(out, "is the camera plugged in?");

  EXPECT_EQ(run_command(binary() + " --config " + c.config.string(), &out), 1);
  EXPECT_CONTAINS(out, "a replay folder, or --left-device and --right-device");

  EXPECT_EQ(run_command(binary() + " --config " + c.config.string() + " --replay " +
                            (c.dir / "replay").string() + " --replay-rate fast",
                        &out),
            1);
  EXPECT_CONTAINS(out, "--replay-rate = fast");

  const fs::path bad = c.dir / "bad.yml";
  std::ofstream(bad)
      << "rig: rig.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: -1}]\n";
  EXPECT_EQ(run_command(binary() + " --config " + bad.string() + " --replay x", &out), 1);
  EXPECT_CONTAINS(out, "zones[0].distance_m = -1");

  std::ofstream(bad) << "rig: nowhere.yml\nskin_model: m.yml\nhazard: [0, 0, 2]\n"
                        "zones: [{name: a, kind: stop, distance_m: 1}]\n";
  EXPECT_EQ(run_command(binary() + " --config " + bad.string() + " --replay x", &out), 1);
  EXPECT_CONTAINS(out, "nowhere.yml: no such rig file");

  EXPECT_EQ(run_command(binary() + " --config " + c.config.string() + " --replay " +
                            (c.dir / "missing").string(),
                        &out),
            1);
  EXPECT_CONTAINS(out, "missing: not a replay folder");
  EXPECT_EQ(run_command(binary() + " --help", &out), 0);
  EXPECT_CONTAINS(out, "usage: headloc-monitor --config C");
}

std::string read_file_text(const fs::path& p) { return test::read_text(p); }

TEST(MonitorApp, ServesTheLiveViewAndWritesMetricsOnSigusr1) {
  const Cell& c = cell();
  const int port = testing_servers::free_port();
  const fs::path events = c.dir / "view_events.jsonl", output = c.dir / "view_out.txt";
  fs::remove(events);
  // One frame a second: the run lasts long enough to be asked (and ends by itself anyway).
  const pid_t pid = testing_servers::spawn(
      {binary(), "--config", c.config.string(), "--replay", (c.dir / "replay").string(),
       "--replay-rate", "1", "--view-port", std::to_string(port), "--events", events.string()},
      output.string());
  ASSERT_GT(pid, 0);
  const bool up = testing_servers::wait_for([&] { return testing_servers::port_accepts(port); },
                                            std::chrono::seconds(60));
  std::string metrics, snapshot, page;
  if (up) {
    metrics = testing_servers::http_request(port, "GET /metrics HTTP/1.1\r\n\r\n");
    snapshot = testing_servers::http_request(port, "GET /snapshot.jpg HTTP/1.1\r\n\r\n");
    page = testing_servers::http_request(port, "GET / HTTP/1.1\r\n\r\n");
    ::kill(pid, SIGUSR1);
    testing_servers::wait_for(
        [&] { return read_file_text(events).find("\"requested\": true") != std::string::npos; },
        std::chrono::seconds(20));
  }
  ::kill(pid, SIGTERM);
  int status = -1;
  ::waitpid(pid, &status, 0);
  const std::string out = read_file_text(output);
  ASSERT_TRUE(up) << out;
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out;
  EXPECT_CONTAINS(out, "live view: http://127.0.0.1:" + std::to_string(port) + "/");
  EXPECT_CONTAINS(metrics, "HTTP/1.1 200 OK");
  EXPECT_CONTAINS(metrics, "\"latency_ms\": {");
  EXPECT_CONTAINS(page, "<img src=\"/stream.mjpg\"");
  ASSERT_NE(snapshot.find("\r\n\r\n"), std::string::npos) << snapshot.substr(0, 200);
  const std::string jpeg = snapshot.substr(snapshot.find("\r\n\r\n") + 4);
  const cv::Mat img = cv::imdecode(std::vector<uchar>(jpeg.begin(), jpeg.end()), cv::IMREAD_COLOR);
  EXPECT_EQ(img.size(), cv::Size(640, 480)) << snapshot.substr(0, 200);
  const std::string log = read_file_text(events);
  EXPECT_CONTAINS(log, "\"event\": \"metrics\", \"requested\": true");
}

TEST(MonitorApp, ViewOptionsAreChecked) {
  const Cell& c = config_only();
  const std::string run =
      binary() + " --config " + c.config.string() + " --replay " + (c.dir / "replay").string();
  std::string out;
  EXPECT_EQ(run_command("env -u DISPLAY -u WAYLAND_DISPLAY " + run + " --view window", &out), 1);
  EXPECT_CONTAINS(out, "headloc-monitor: error: --view window: no display");
  EXPECT_EQ(run_command(run + " --view browser", &out), 1);
  EXPECT_CONTAINS(out, "--view = browser");
  EXPECT_EQ(run_command(run + " --view-port 70000", &out), 1);
  EXPECT_CONTAINS(out, "--view-port = 70000");
  EXPECT_EQ(run_command(run + " --view-port 0 --view-bind localhost", &out), 1);
  EXPECT_CONTAINS(out, "--view-bind = 'localhost'");
  EXPECT_EQ(run_command(run + " --view-port 0 --view-fps -2", &out), 1);
  EXPECT_CONTAINS(out, "--view-fps = -2");
}

// --replay-reset-at is rehearsal only: a replay at max rate, never cameras or a paced replay.
TEST(MonitorApp, ReplayResetIsRefusedWithCamerasAndPacedReplays) {
  MonitorAppOptions o;
  o.config = "cell.yml";
  o.left_device = "/dev/video0";
  o.right_device = "/dev/video2";
  o.replay_reset_frames = {0, 15};
  try {
    o.validate();
    FAIL() << "cameras with --replay-reset-at were accepted";
  } catch (const OptionError& e) {
    EXPECT_CONTAINS(std::string(e.what()), "--replay-reset-at = 0");
    EXPECT_CONTAINS(std::string(e.what()), "only with --replay DIR and --replay-rate max");
  }
  o.left_device.clear();
  o.right_device.clear();
  o.replay = "replay";
  o.replay_rate_fps = 30;
  EXPECT_THROW(o.validate(), OptionError);
  o.replay_rate_fps = 0;
  EXPECT_NO_THROW(o.validate());
  o.replay_reset_frames.clear();
  EXPECT_NO_THROW(o.validate());
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The monitor never drops a head as "the shoulder of another person's head": a kneeling worker
// beside a standing one must count.
TEST(MonitorHeadOptions, TheConfigsHeadSettingsReachTheLocator) {
  const LocatePipelineOptions defaults = monitor_pipeline_options(HeadSettings{});
  const LocatePipelineOptions workcell = LocatePipelineOptions::workcell_defaults();
  EXPECT_EQ(defaults.head.score_threshold, workcell.head.score_threshold);
  EXPECT_EQ(defaults.head.min_below_fill, workcell.head.min_below_fill);
  EXPECT_EQ(defaults.head.max_level_share, workcell.head.max_level_share);
  EXPECT_EQ(defaults.head.centre_front_window_m, workcell.head.centre_front_window_m);
  HeadSettings s;
  s.score_threshold = 0.5;
  s.min_below_fill = 0;
  s.max_level_share = 1;
  s.centre_front_window_m = 0.25;
  const HeadLocatorOptions m = monitor_head_options(monitor_pipeline_options(s));
  EXPECT_EQ(m.score_threshold, 0.5);
  EXPECT_EQ(m.min_below_fill, 0.0);
  EXPECT_EQ(m.max_level_share, 1.0);
  EXPECT_EQ(m.centre_front_window_m, 0.25);
  EXPECT_NO_THROW(m.validate());
}

TEST(MonitorHeadOptions, OneHeadPerPersonIsOffAndTheBorderFollowsTheEngine) {
  LocatePipelineOptions o = LocatePipelineOptions::workcell_defaults();
  ASSERT_GT(o.head.same_person_radius_m, 0.0);  // on in headloc locate
  const HeadLocatorOptions m = monitor_head_options(o);
  EXPECT_EQ(m.same_person_radius_m, 0.0);
  EXPECT_EQ(m.unreliable_left_px, o.disparity.max_disparity);
  EXPECT_NO_THROW(m.validate());
}

}  // namespace
}  // namespace headloc
