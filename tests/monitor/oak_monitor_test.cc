// headloc-monitor on a real camera (data/oak: a Luxonis OAK-D looking straight down on a sunlit
// passage; docs/monitor.md, "A real camera: the OAK-D recording"), through run_monitor_app and the
// real pipeline: the background learned from the empty passage (data/oak/empty) and a person
// walking under the hazard (data/oak/walk). With presence.measured_only the empty passage has
// nobody in it and the person is followed from the frame he enters; the pictures the monitor
// writes (--background-picture, --view-folder) are there and have the sizes they should. Release
// pass only (1280x800 frames through the whole pipeline).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/monitor/config.h"
#include "monitor_app.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

const fs::path kData = fs::path(HEADLOC_SOURCE_DIR) / "data" / "oak";

struct Line {
  std::string frame, state;
  std::optional<double> nearest_m;
};

std::vector<Line> read_status(const fs::path& file) {
  std::vector<Line> lines;
  std::ifstream in(file);
  for (std::string text; std::getline(in, text);) {
    const nlohmann::json j = nlohmann::json::parse(text);
    Line l{j.at("frame").get<std::string>(), j.at("state").get<std::string>(), std::nullopt};
    if (!j.at("nearest_m").is_null()) l.nearest_m = j.at("nearest_m").get<double>();
    lines.push_back(l);
  }
  return lines;
}

// The cell of docs/monitor.md's OAK section: the hazard on the floor under the camera, the
// floor taken as level 2.7 m below it (the passage's ground at about 25 px), the clip's frames
// 0.5 s apart (every 15th), so the frame deadline is 1 s.
fs::path write_config(const fs::path& dir, bool measured_only) {
  fs::path config = dir / "oak.yml";
  std::ofstream(config) << "rig: " << (kData / "walk" / "rig.yml").string() << "\n"
                        << "skin_model: " << HEADLOC_SOURCE_DIR << "/models/skin_default.yml\n"
                        << "background: background.yml\n"
                        << "hazard: [0, 0, 2.7]\n"
                        << "floor_plane: [0, 0, -1, 2.7]\n"
                        << "zones:\n"
                        << "  - {name: approach, kind: warning, distance_m: 2.5}\n"
                        << "  - {name: danger, kind: stop, distance_m: 1.6}\n"
                        << "presence: {learn_frames: 6"
                        << (measured_only ? ", measured_only: true, min_valid_share: 0.0625" : "")
                        << "}\n"
                        << "faults: {frame_deadline_ms: 1000, watchdog_ms: 1500}\n"
                        << "coverage: {warn_only: true}\n";
  return config;
}

std::vector<Line> run(const fs::path& config, const fs::path& replay, const fs::path& status,
                      const fs::path& views = {}) {
  MonitorAppOptions o;
  o.config = config;
  o.replay = replay;
  o.status_log = status;
  o.replay_budget_ms = 30;
  o.view_folder = views;
  o.view_fps = 0;
  std::ostringstream out;
  EXPECT_EQ(run_monitor_app(o, out), kExitOk) << out.str();
  return read_status(status);
}

TEST(OakMonitor, MeasuredOnlyPresenceSeesNobodyInTheEmptyPassageAndFollowsThePerson) {
  const fs::path dir = test::process_temp_dir("oak_monitor");
  const fs::path config = write_config(dir, true);
  MonitorAppOptions learn;
  learn.config = config;
  learn.replay = kData / "empty";
  learn.learn_background = true;
  learn.commission.background_picture = dir / "background.jpg";
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(learn, out), kExitOk) << out.str();
  EXPECT_NE(out.str().find("background learned from 6 frames"), std::string::npos) << out.str();
  const cv::Mat picture = cv::imread((dir / "background.jpg").string(), cv::IMREAD_COLOR);
  EXPECT_EQ(picture.size(), cv::Size(2 * 1280, 800)) << "the left image beside the map";

  // The frames it learned from: nobody (the interpolated disparity alone puts a person-sized
  // blob 0.07-0.64 m from the hazard into every one of them: docs/monitor.md).
  for (const Line& l : run(config, kData / "empty", dir / "empty.jsonl"))
    EXPECT_FALSE(l.nearest_m) << "frame " << l.frame << ": a person at " << *l.nearest_m << " m";

  // The walk: frame 0 before he enters (nobody), then seen in every frame as he walks in at the
  // left, under the hazard in frame 3 (STOP) and out at the right.
  const std::vector<Line> walk = run(config, kData / "walk", dir / "walk.jsonl", dir / "views");
  ASSERT_EQ(walk.size(), 7u);
  EXPECT_FALSE(walk[0].nearest_m);
  for (size_t i = 1; i < walk.size(); ++i)
    EXPECT_TRUE(walk[i].nearest_m) << "frame " << walk[i].frame << ": the person is not seen";
  ASSERT_TRUE(walk[3].nearest_m);
  EXPECT_LT(*walk[3].nearest_m, 0.3);
  EXPECT_EQ(walk[3].state, "STOP");
  for (const Line& l : walk) {
    const cv::Mat view = cv::imread((dir / "views" / (l.frame + ".jpg")).string());
    EXPECT_EQ(view.size(), cv::Size(1280, 800)) << l.frame;
  }
}

TEST(OakMonitor, ThePictureOptionsAreRefusedWhereTheyDoNothing) {
  MonitorAppOptions o;
  o.config = "cell.yml";
  o.replay = kData / "walk";
  o.commission.background_picture = "b.jpg";  // without --learn-background
  EXPECT_THROW(o.validate(), OptionError);
  o.commission.background_picture.clear();
  o.learn_background = true;
  o.view_folder = "views";  // the monitor does not run
  EXPECT_THROW(o.validate(), OptionError);
  o.learn_background = false;
  EXPECT_NO_THROW(o.validate());
}

TEST(OakMonitor, MeasuredOnlyIsReadFromTheConfigAndAMalformedValueIsRefused) {
  const fs::path file = "cell.yml";
  const std::string head =
      "rig: rig.yml\nhazard: [0, 0, 2]\nzones:\n  - {name: danger, kind: stop, distance_m: 1.6}\n";
  EXPECT_FALSE(parse_monitor_config(head, file).presence.measured_only);
  EXPECT_TRUE(parse_monitor_config(head + "presence: {measured_only: true}\n", file)
                  .presence.measured_only);
  EXPECT_THROW(parse_monitor_config(head + "presence: {measured_only: sometimes}\n", file),
               FileError);
}

}  // namespace
}  // namespace headloc
