// The coverage map end to end (issue 15 item 5): on a small rendered cell, headloc-monitor
// --learn-background (the real pipeline) reports the map and draws its picture, and the map from
// the learned background agrees with the renderer's truth (ray casting from both cameras); the
// start-up check refuses a stop zone the cameras do not see, names where it is, and with
// coverage.warn_only runs with a warning on stderr and an event; --print-coverage writes the
// picture.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "../common/rendered_scenes.h"
#include "coverage_check.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/coverage.h"
#include "headloc/testing/synthetic_scene.h"
#include "monitor_app.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "text: " << (text)

constexpr double kMinAgreement = 0.95;   // the acceptance, per height
constexpr double kMinHiddenFound = 0.8;  // of the truth's hidden cells, the map's unseen ones
constexpr double kMaxFalseSeen = 0.02;   // cells the map calls seen and the truth does not

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

fs::path fresh_dir(const std::string& name) {
  return testing_scenes::fresh_temp_dir("headloc_coverage", name);
}

// The camera of the issue (640x480, f 560) over a floor with a cabinet 1.5 m tall in front of the
// hazard's left and a robot base behind it. (At 320x240 the walls' tiled photos repeat every 42
// px, within the engine's 64: the background then holds a wall 0.7 m away, wrongly, and the map
// calls much of the 1.8 m level hidden: the strict side, but not this test's.)
SyntheticSceneOptions small_cell() {
  SyntheticSceneOptions o = testing_scenes::workcell_camera();
  SyntheticBox cabinet;
  cabinet.floor_xy_m = {-0.3, 3.0};
  cabinet.size_m = {0.7, 0.45, 1.5};
  cabinet.texture_index = 4;
  SyntheticBox robot;
  robot.floor_xy_m = {0.5, 4.3};
  robot.size_m = {0.5, 0.5, 0.8};
  robot.texture_index = 3;
  o.boxes = {cabinet, robot};
  return o;
}

// A floor point of the world (x, y) in the rendered camera's left rectified frame.
cv::Vec3d world_floor_to_left(const SyntheticSceneOptions& o, double x, double y) {
  const double s = std::sin(o.tilt_rad), c = std::cos(o.tilt_rad), h = o.camera_height_m;
  return {x, -y * s + h * c, y * c + h * s};
}

TEST(CoverageRendered, LearnBackgroundReportsAMapThatMatchesTheRenderersTruth) {
  const fs::path dir = fresh_dir("rendered");
  const SyntheticSceneOptions o = small_cell();
  ReplayRecorder rec(dir / "replay");
  const SyntheticTextures& tex = testing_scenes::face_textures();
  Rig rig;
  for (int i = 0; i < 2; ++i) {
    SyntheticSceneOptions oi = o;
    oi.seed = static_cast<std::uint64_t>(i) + 1;
    const SyntheticScene s = render_scene(oi, tex);
    rig = s.rig;
    rec.write(StereoFrame{s.left, s.right, i * 33333333LL, i * 33333333LL, "", 0, std::nullopt});
  }
  write_rig(rig, dir / "rig.yml");  // with the renderer's floor
  const cv::Vec3d hazard = world_floor_to_left(o, 0.4, 3.7);
  std::ofstream(dir / "cell.yml") << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                                  << "/models/skin_default.yml\nhazard: [" << hazard[0] << ", "
                                  << hazard[1] << ", " << hazard[2] << "]\nzones:\n"
                                  << "  - {name: near, kind: slow, distance_m: 1.6}\n"
                                  << "  - {name: danger, kind: stop, distance_m: 1.2}\n"
                                  << "presence: {learn_frames: 2}\n";
  MonitorAppOptions ao;
  ao.config = dir / "cell.yml";
  ao.replay = dir / "replay";
  ao.learn_background = true;
  ao.commission.coverage_picture = dir / "coverage.png";
  ao.events = dir / "events.jsonl";
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(ao, out), kExitOk) << out.str();
  EXPECT_CONTAINS(out.str(), "coverage map: ");
  EXPECT_CONTAINS(out.str(), "hidden parts from the learned background");
  EXPECT_CONTAINS(out.str(), "stop zone 'danger' (");
  EXPECT_CONTAINS(out.str(), "coverage check: ");
  EXPECT_CONTAINS(read_text(dir / "events.jsonl"), "\"event\": \"coverage_map\"");
  const cv::Mat picture = cv::imread((dir / "coverage.png").string());
  ASSERT_FALSE(picture.empty());
  EXPECT_GE(picture.cols, 560);

  // The map from the files, against the truth of the same cells.
  const MonitorConfig config = read_monitor_config(dir / "cell.yml");
  const BackgroundModel background = read_background(dir / "background.yml");
  const CoverageMap map = monitor_coverage(config, rig, *rig.floor_plane, &background);
  const CoverageMap view_only = monitor_coverage(config, rig, *rig.floor_plane, nullptr);
  const CoverageOptions options = monitor_coverage_options(config);
  const SyntheticStaticGeometry geometry(o, tex);
  for (int h = 0; h < static_cast<int>(map.heights_m.size()); ++h) {
    int cells = 0, agree = 0, false_seen = 0, hidden = 0, hidden_found = 0, view_only_agree = 0;
    for (int r = 0; r < map.rows; ++r)
      for (int c = 0; c < map.cols; ++c) {
        const cv::Vec3d p = map.point_left(h, r, c);
        const bool in_view = image_view_of(rig, options, p) == CellView::kSeen;
        const bool visible = geometry.visible_from_left(p) && geometry.visible_from_right(p);
        const bool truth = in_view && visible;
        ++cells;
        agree += map.seen(h, r, c) == truth;
        view_only_agree += view_only.seen(h, r, c) == truth;
        false_seen += map.seen(h, r, c) && !truth;
        if (in_view && !visible) {
          ++hidden;
          hidden_found += !map.seen(h, r, c);
        }
      }
    const double share = static_cast<double>(agree) / cells;
    std::cout << "at " << map.heights_m[h] << " m: agree " << share << " of " << cells
              << " cells (view only " << static_cast<double>(view_only_agree) / cells
              << "), truth hidden " << hidden << ", of them unseen in the map " << hidden_found
              << ", map seen where truth not " << false_seen << "\n";
    EXPECT_GE(share, kMinAgreement) << "height " << map.heights_m[h];
    EXPECT_LE(static_cast<double>(false_seen) / cells, kMaxFalseSeen);
    if (h == 0) {
      // The cabinet and the robot hide floor at 0.3 m: the occlusion check must find it.
      ASSERT_GE(hidden, 40);
      EXPECT_GE(static_cast<double>(hidden_found) / hidden, kMinHiddenFound);
      EXPECT_LT(view_only_agree, agree);
    }
  }
  fs::remove_all(dir);
}

// A replay of one grey pair and a rig whose floor is 2 m under a level camera: a stop zone of
// 1.6 m around a hazard 3 m ahead reaches under the image's lower edge towards the camera.
struct Blind {
  fs::path dir, config;
};
Blind blind_cell(const std::string& name, const std::string& extra) {
  Blind b;
  b.dir = fresh_dir(name);
  Rig rig = make_rectified_rig({640, 480}, 480, {320, 240}, 0.12);
  rig.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
  write_rig(rig, b.dir / "rig.yml");
  cv::Mat img(480, 640, CV_8UC3);
  cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
  ReplayRecorder rec(b.dir / "replay");
  rec.write({img, img, 0, 0, "", 0, std::nullopt});
  b.config = b.dir / "cell.yml";
  std::ofstream(b.config) << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                          << "/models/skin_default.yml\nhazard: [0, 2, 3]\nzones:\n"
                             "  - {name: danger, kind: stop, distance_m: 1.6}\n"
                             "faults: {max_processing_ms: 5000, frame_deadline_ms: 5000, "
                             "watchdog_ms: 5000}\n"
                          << extra;
  return b;
}

TEST(CoverageStartUp, ABlindStopZoneIsRefusedWithWhereItIs) {
  const Blind b = blind_cell("refused", "");
  MonitorAppOptions o;
  o.config = b.config;
  o.replay = b.dir / "replay";
  o.status_log = b.dir / "status.jsonl";
  std::ostringstream out;
  try {
    run_monitor_app(o, out);
    ADD_FAILURE() << "expected the start-up check to refuse: " << out.str();
  } catch (const FileError& e) {
    const std::string m = e.what();
    EXPECT_CONTAINS(m, "cell.yml: stop zone 'danger': ");
    EXPECT_CONTAINS(m, "% of its floor not seen at 1.0 m (out of the cameras' view), within ");
    EXPECT_CONTAINS(m, "m of the hazard, towards the camera");
    EXPECT_CONTAINS(m, "coverage.max_uncovered_stop_share = 5%");
    // No background learned yet: the check ran on the view and says that it could not do more.
    EXPECT_CONTAINS(m, "no background learned yet");
    EXPECT_CONTAINS(m, "coverage.warn_only: true runs anyway");
  }
  EXPECT_FALSE(fs::exists(o.status_log));  // nothing ran
  // A limit above its share passes.
  const Blind wide = blind_cell("limit", "coverage: {max_uncovered_stop_share: 0.9}\n");
  o.config = wide.config;
  o.replay = wide.dir / "replay";
  o.max_frames = 1;
  std::ostringstream ok;
  EXPECT_EQ(run_monitor_app(o, ok), kExitOk) << ok.str();
  fs::remove_all(b.dir);
  fs::remove_all(wide.dir);
}

TEST(CoverageStartUp, WarnOnlyRunsWithAWarningOnStderrAndAnEvent) {
  const Blind b = blind_cell("warn", "coverage: {warn_only: true}\n");
  MonitorAppOptions o;
  o.config = b.config;
  o.replay = b.dir / "replay";
  o.events = b.dir / "events.jsonl";
  o.max_frames = 1;
  std::ostringstream out;
  testing::internal::CaptureStderr();
  const int status = run_monitor_app(o, out);
  const std::string err = testing::internal::GetCapturedStderr();
  EXPECT_EQ(status, kExitOk) << out.str();
  EXPECT_CONTAINS(err, "WARNING: ");
  EXPECT_CONTAINS(err, "stop zone 'danger': ");
  EXPECT_CONTAINS(err, "towards the camera");
  EXPECT_CONTAINS(err, "a person there is NOT seen");
  EXPECT_CONTAINS(err, "coverage.warn_only: true");
  EXPECT_CONTAINS(out.str(), "static objects that hide part of them are not checked");
  const std::string events = read_text(o.events);
  EXPECT_CONTAINS(events, "\"event\": \"coverage_blind\"");
  EXPECT_CONTAINS(events, "towards the camera");
  fs::remove_all(b.dir);
}

TEST(CoverageStartUp, PrintCoverageWritesThePictureAndReadsBack) {
  const Blind b = blind_cell("print", "");
  MonitorAppOptions o;
  o.config = b.config;
  o.print_coverage = true;
  o.commission.coverage_picture = b.dir / "map.png";
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), kExitOk);
  EXPECT_CONTAINS(out.str(), "the cameras' view only: occlusion by static objects NOT checked");
  EXPECT_CONTAINS(out.str(), "coverage check: REFUSES TO START: stop zone 'danger'");
  const MonitorConfig config = read_monitor_config(b.config);
  const Rig rig = read_rig(b.dir / "rig.yml");
  const CoverageMap map = monitor_coverage(config, rig, *rig.floor_plane, nullptr);
  const cv::Mat picture = cv::imread(o.commission.coverage_picture.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(picture.empty());
  EXPECT_EQ(picture.rows, 20 + map.rows * 4 + 10 + 48);
  EXPECT_EQ(picture.cols, std::max(560, 3 * map.cols * 4 + 4 * 10));
  int seen = 0, out_of_view = 0;
  for (int r = 0; r < picture.rows; ++r)
    for (int c = 0; c < picture.cols; ++c) {
      const auto& px = picture.at<cv::Vec3b>(r, c);
      seen += px == cv::Vec3b(150, 220, 150);
      out_of_view += px == cv::Vec3b(90, 90, 90);
    }
  EXPECT_GT(seen, 1000);
  EXPECT_GT(out_of_view, 1000);
  // Options: the picture only with --learn-background or --print-coverage.
  MonitorAppOptions bad;
  bad.config = b.config;
  bad.replay = b.dir / "replay";
  bad.commission.coverage_picture = b.dir / "x.png";
  EXPECT_THROW(bad.validate(), OptionError);
  fs::remove_all(b.dir);
}

}  // namespace
}  // namespace headloc
