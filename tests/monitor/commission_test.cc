// headloc-monitor commissioning a rendered cell (issue 15, docs/commissioning.md): the floor
// fitted to the learned background (--learn-background), refused where the floor is not seen,
// and the hazard from an ArUco marker (--locate-hazard-marker), written into the config with a
// backup, all through run_monitor_app and the real pipeline; the config rewriting on its own.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "../common/commissioning_cell.h"
#include "commission.h"
#include "headloc/core/error.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "monitor_app.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using namespace testing_commission;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "output: " << (text)

constexpr double kMaxNormalDeg = 1.0;  // the acceptance
constexpr double kMaxHeightM = 0.02;
constexpr double kMaxHazardM = 0.03;
constexpr int kFrames = 3;

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

struct Replay {
  fs::path dir, config;
  Rig truth;              // the renderer's rig (floor and all)
  cv::Vec3d marker_left;  // the marker's true centre
};

// kFrames rendered frames of a scene (different sensor noise), a rig without a floor and a
// config learning the background from kFrames frames.
Replay make_replay(const std::string& name, SyntheticSceneOptions o) {
  Replay r;
  r.dir =
      fs::temp_directory_path() / ("headloc_commission_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(r.dir);
  fs::create_directories(r.dir);
  ReplayRecorder rec(r.dir / "replay");
  for (int i = 0; i < kFrames; ++i) {
    o.seed = static_cast<std::uint64_t>(i) + 1;
    const SyntheticScene s = render_scene(o, textures());
    r.truth = s.rig;
    if (!s.posters.empty()) r.marker_left = s.posters.back().center_left;
    rec.write(StereoFrame{s.left, s.right, i * 33333333LL, i * 33333333LL, "", 0, std::nullopt});
  }
  Rig no_floor = r.truth;
  no_floor.floor_plane.reset();
  no_floor.camera_height.reset();
  write_rig(no_floor, r.dir / "rig.yml");
  r.config = r.dir / "cell.yml";
  std::ofstream(r.config) << "# the cell of the commissioning test\nrig: rig.yml\nskin_model: "
                          << HEADLOC_SOURCE_DIR << "/models/skin_default.yml\n"
                          << "hazard: [0, 0.5, 2.5]   # typed by hand\n"
                          << "zones:\n  - {name: danger, kind: stop, distance_m: 1.6}\n"
                          << "presence: {learn_frames: " << kFrames << "}\n";
  return r;
}

MonitorAppOptions options_for(const Replay& r) {
  MonitorAppOptions o;
  o.config = r.config;
  o.replay = r.dir / "replay";
  return o;
}

TEST(CommissionFloor, LearnBackgroundFitsTheFloorAndWritesItIntoARigWithout) {
  CellOptions c;
  c.board = c.marker = false;
  const Replay r = make_replay("floor", cell_options(c));
  MonitorAppOptions o = options_for(r);
  o.learn_background = true;
  o.commission.floor_picture = r.dir / "floor.png";
  o.events = r.dir / "events.jsonl";
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), kExitOk) << out.str();
  EXPECT_CONTAINS(out.str(), "floor fitted from the background");
  EXPECT_CONTAINS(out.str(), "wrote floor_plane and camera_height into");
  const Rig rig = read_rig(r.dir / "rig.yml");
  ASSERT_TRUE(rig.floor_plane) << out.str();
  const double angle = plane_angle_deg(*rig.floor_plane, *r.truth.floor_plane);
  const double height = *rig.camera_height - *r.truth.camera_height;
  std::cout << "background floor: normal error " << angle << " deg, height error " << height * 1000
            << " mm\n"
            << out.str();
  EXPECT_LT(angle, kMaxNormalDeg);
  EXPECT_LT(std::abs(height), kMaxHeightM);
  EXPECT_FALSE(read_rig(r.dir / "rig.yml.bak").floor_plane.has_value());
  EXPECT_TRUE(fs::exists(r.dir / "floor.png"));
  EXPECT_CONTAINS(read_text(r.dir / "events.jsonl"), "\"event\": \"floor_fitted\"");
  // Again: the rig has a floor now, so it is only compared, not rewritten.
  std::ostringstream again;
  ASSERT_EQ(run_monitor_app(o, again), kExitOk);
  EXPECT_CONTAINS(again.str(), "the rig's floor differs by 0.00 deg");
  EXPECT_CONTAINS(again.str(), "not written");
  EXPECT_CONTAINS(again.str(), "floor_plane: [");
  fs::remove_all(r.dir);
}

TEST(CommissionFloor, RefusedWhenTheFloorIsNotSeenAndSaysWhy) {
  // A camera looking level at a wall 1.5 m away: no floor in view.
  CellOptions c;
  c.board = c.marker = false;
  SyntheticSceneOptions so = cell_options(c);
  so.tilt_rad = 0;
  so.room_depth_m = 1.5;
  so.boxes.clear();
  const Replay r = make_replay("wall", so);
  MonitorAppOptions o = options_for(r);
  o.learn_background = true;
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), kExitOk) << out.str();
  EXPECT_CONTAINS(out.str(), "floor: not fitted from the background: ");
  EXPECT_CONTAINS(out.str(), "headloc-calibrate --rig");
  EXPECT_FALSE(read_rig(r.dir / "rig.yml").floor_plane.has_value());
  EXPECT_FALSE(fs::exists(r.dir / "rig.yml.bak"));
  // Asked to write it: an error (the background itself was written).
  o.commission.write_floor = true;
  std::ostringstream forced;
  EXPECT_THROW(run_monitor_app(o, forced), Error);
  EXPECT_TRUE(fs::exists(r.dir / "background.yml"));
  fs::remove_all(r.dir);
}

TEST(CommissionHazard, MarkerAtTheRobotBaseWithinThreeCm) {
  CellOptions c;
  c.board = false;
  const Replay r = make_replay("marker", cell_options(c));
  MonitorAppOptions o = options_for(r);
  o.commission.locate_hazard_marker = kMarkerId;
  o.commission.marker_side_m = kMarkerSideM;
  o.events = r.dir / "events.jsonl";
  const std::string before = read_text(r.config);
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), kExitOk) << out.str();
  EXPECT_CONTAINS(out.str(), "hazard located: marker 7 in 3 of 3 frames");
  const MonitorConfig config = read_monitor_config(r.config);
  const double error = cv::norm(config.hazard_left - r.marker_left);
  std::cout << "hazard error " << error * 1000 << " mm\n" << out.str();
  EXPECT_LT(error, kMaxHazardM);
  EXPECT_EQ(read_text(fs::path(r.config.string() + ".bak")), before);
  const std::string after = read_text(r.config);
  EXPECT_CONTAINS(after, "# the cell of the commissioning test\n");  // the rest kept
  EXPECT_CONTAINS(after, "# ArUco marker 7 (4x4_50)");
  EXPECT_EQ(after.find("typed by hand"), std::string::npos);
  EXPECT_CONTAINS(read_text(r.dir / "events.jsonl"), "\"event\": \"hazard_located\"");
  // A marker that is not there: refused with what was seen, the config untouched.
  o.commission.locate_hazard_marker = 9;
  std::ostringstream missing;
  try {
    run_monitor_app(o, missing);
    ADD_FAILURE() << "expected an error";
  } catch (const Error& e) {
    EXPECT_CONTAINS(e.what(), "not located in 3 frames");
    EXPECT_CONTAINS(e.what(), "markers seen: left 7; right 7");
  }
  EXPECT_EQ(read_text(r.config), after);
  fs::remove_all(r.dir);
}

TEST(CommissionHazard, OptionsAreCheckedBeforeAnythingRuns) {
  MonitorAppOptions o;
  o.config = "cell.yml";
  o.replay = "replay";
  o.commission.locate_hazard_marker = 50;  // 4x4_50 has ids 0..49
  EXPECT_THROW(o.validate(), OptionError);
  o.commission.locate_hazard_marker = 3;
  o.commission.marker_dictionary = "9x9_50";
  EXPECT_THROW(o.validate(), OptionError);
  o.commission.marker_dictionary = "4x4_50";
  o.learn_background = true;
  EXPECT_THROW(o.validate(), OptionError);
  o.learn_background = false;
  o.commission.locate_hazard_marker = -1;
  o.commission.write_floor = true;  // only with --learn-background
  EXPECT_THROW(o.validate(), OptionError);
}

TEST(ConfigHazard, ReplacesFlowAndBlockFormsAndAppendsWhenMissing) {
  const cv::Vec3d h(0.1, 1.25, 3.5);
  EXPECT_EQ(replace_config_hazard("rig: r.yml\nhazard: [0, 0, 2]  # old\nzones: []\n", h, "new"),
            "rig: r.yml\nhazard: [0.1000, 1.2500, 3.5000]  # new\nzones: []\n");
  EXPECT_EQ(replace_config_hazard("hazard:\n  - 0\n  - 0\n  - 2\nrig: r.yml\n", h, ""),
            "hazard: [0.1000, 1.2500, 3.5000]\nrig: r.yml\n");
  EXPECT_EQ(replace_config_hazard("rig: r.yml", h, ""),
            "rig: r.yml\nhazard: [0.1000, 1.2500, 3.5000]\n");
  // A nested key named hazard is not the top-level one.
  EXPECT_EQ(replace_config_hazard("x:\n  hazard: 1\nhazard: [1, 2, 3]\n", h, ""),
            "x:\n  hazard: 1\nhazard: [0.1000, 1.2500, 3.5000]\n");
}

TEST(ConfigHazard, WriteRefusesAConfigThatDoesNotParseAndKeepsIt) {
  const fs::path dir =
      fs::temp_directory_path() / ("headloc_cfg_hazard_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path config = dir / "cell.yml";
  const std::string broken = "rig: rig.yml\nhazard: [0, 0, 2]\nzones: {name: x\n";  // malformed
  std::ofstream(config) << broken;
  EXPECT_THROW(write_config_hazard(config, {0, 1, 3}, ""), Error);
  EXPECT_EQ(read_text(config), broken);
  EXPECT_FALSE(fs::exists(dir / "cell.yml.bak"));
  EXPECT_THROW(write_config_hazard(dir / "missing.yml", {0, 1, 3}, ""), FileError);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace headloc
