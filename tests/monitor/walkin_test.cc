// End to end on a rendered walk-in (lib/testing): a person walks up to the hazard and back, with a
// few frames where the right camera is black. The frames go through a replay folder, the run loop,
// the status and event logs; the perception is the renderer's ground truth (heads and disparity),
// so this checks the monitor, not the vision (tests of the vision live with lib/head).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "walk_replay.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using testing_walk::StatusRow;
using testing_walk::TruthPerception;

constexpr int kFrames = 40;
constexpr int kBlackFirst = 8, kBlackLast = 10;  // right camera black on these frames
constexpr double kDistanceTol = 0.03;            // m: head centre vs feet position of the renderer
const cv::Point2d kHazardFloor(0.0, 2.0);        // world floor position of the hazard

fs::path temp_dir(const std::string& name) {
  return testing_scenes::fresh_temp_dir("headloc_walkin", name);
}

// Person's feet along the walk: in from 3.5 m to 0.3 m from the hazard, then back out.
cv::Point2d person_floor(int i) {
  const int half = kFrames / 2;
  const double s = i < half ? static_cast<double>(i) / (half - 1)
                            : static_cast<double>(kFrames - 1 - i) / (half - 1);
  return {0.0, kHazardFloor.y + 3.5 - 3.2 * s};
}

double true_distance(int i) { return cv::norm(person_floor(i) - kHazardFloor); }

struct WalkIn {
  fs::path dir;
  Rig rig;
  cv::Vec3d hazard_left;
  TruthPerception perception;
  cv::Mat empty_disparity;
};

// Renders once per test program (about a second at 320x240).
const WalkIn& walk_in() {
  static const WalkIn made = [] {
    WalkIn w;
    w.dir = temp_dir("replay");
    SyntheticSceneOptions o = testing_scenes::walk_camera();
    // The hazard: a head-height point above the hazard's floor position.
    w.hazard_left = testing_scenes::head_centre_at(o, kHazardFloor);
    w.empty_disparity = render_scene(o, testing_scenes::face_textures()).disparity;
    testing_walk::RecordedWalk r =
        testing_walk::record_walk(w.dir, o, {kFrames, person_floor, 100}, 33333333LL,
                                  [](int i) { return i >= kBlackFirst && i <= kBlackLast; });
    w.rig = r.rig;
    w.perception = std::move(r.perception);
    return w;
  }();
  return made;
}

MonitorConfig config(const WalkIn& w, double hold_s, bool interlock) {
  MonitorConfig c = testing_walk::walk_config(w.dir, w.hazard_left,
                                              {{"approach", ZoneKind::kWarning, 2.6},
                                               {"near", ZoneKind::kSlow, 1.8},
                                               {"danger", ZoneKind::kStop, 1.0}});
  c.state_machine.hold_time_s = hold_s;
  c.state_machine.restart_interlock = interlock;
  return c;
}

// The status log: every line must be of the monitor's form.
std::vector<StatusRow> read_status(const fs::path& p) {
  std::vector<StatusRow> rows;
  for (StatusRow& r : testing_walk::read_status(p)) {
    EXPECT_TRUE(r.matched) << r.faults;
    if (r.matched) rows.push_back(std::move(r));
  }
  return rows;
}

int count_state_events(const fs::path& p) {
  std::ifstream in(p);
  int n = 0;
  for (std::string line; std::getline(in, line);)
    if (line.find("\"event\": \"state\"") != std::string::npos) ++n;
  return n;
}

RunSummary run(const WalkIn& w, const MonitorConfig& c, PerceptionPipeline& perception,
               const fs::path& out, std::optional<BackgroundModel> background = std::nullopt) {
  Monitor monitor(c, w.rig, std::move(background));
  ReplaySource source(w.dir);
  testing_walk::RunLogs logs(out);
  RunOptions ro;
  ro.lossless = true;
  return run_monitor(monitor, source, perception, logs.outputs, ro);
}

TEST(WalkIn, StateFollowsTheDistanceWithinOneFrameAndBlackFramesFault) {
  const WalkIn& w = walk_in();
  const fs::path out = temp_dir("exact");
  TruthPerception perception = w.perception;
  // Hold 0 and no interlock: the state must equal what the zones demand on every frame.
  const RunSummary s = run(w, config(w, 0.0, false), perception, out);
  EXPECT_EQ(s.frames, static_cast<std::uint64_t>(kFrames));
  EXPECT_EQ(s.end_reason, "end of replay");
  const auto rows = read_status(out / "status.jsonl");
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));
  const std::vector<Zone> zones = config(w, 0, false).zones;
  int changes = 0;
  for (int i = 0; i < kFrames; ++i) {
    const StatusRow& r = rows[i];
    ASSERT_TRUE(r.nearest) << "frame " << i;
    EXPECT_NEAR(*r.nearest, true_distance(i), kDistanceTol) << "frame " << i;
    const bool black = i >= kBlackFirst && i <= kBlackLast;
    // The zones reach person_margin_m further than the measured point (config.h).
    const double reach = config(w, 0, false).person_margin_m;
    const std::string expected =
        black ? "FAULT"
              : std::string(to_string(classify_distance(zones, true_distance(i) - reach).state));
    EXPECT_EQ(r.state, expected) << "frame " << i << " at " << true_distance(i) << " m";
    if (black) {
      EXPECT_NE(r.faults.find("right_black"), std::string::npos) << r.faults;
    }
    if (i > 0 && rows[i].state != rows[i - 1].state) ++changes;
  }
  // Every state change is in the event log (plus the first: FAULT at start -> the first state).
  EXPECT_EQ(count_state_events(out / "events.jsonl"), changes + 1);
  fs::remove_all(out);
}

TEST(WalkIn, WithHoldAndInterlockNeverLessStrictThanTheZonesDemand) {
  const WalkIn& w = walk_in();
  const fs::path out = temp_dir("hold");
  TruthPerception perception = w.perception;
  run(w, config(w, 0.2, true), perception, out);
  const auto rows = read_status(out / "status.jsonl");
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));
  const std::vector<Zone> zones = config(w, 0, false).zones;
  bool stopped = false;
  for (int i = 0; i < kFrames; ++i) {
    const SafetyState demand = classify_distance(zones, true_distance(i)).state;
    const SafetyState state = *parse_safety_state(rows[i].state);
    EXPECT_GE(strictness(state), strictness(demand)) << "frame " << i;
    stopped = stopped || commands_stop(state);
    // The first frames: FAULT at start needs a reset with the interlock, so the cell stays stopped.
    EXPECT_TRUE(commands_stop(state)) << "frame " << i << ": no reset was given";
  }
  EXPECT_TRUE(stopped);
  fs::remove_all(out);
}

TEST(WalkIn, PresenceWithoutAHeadFromTheLearnedBackground) {
  const WalkIn& w = walk_in();
  const fs::path out = temp_dir("presence");
  TruthPerception perception = w.perception;
  perception.report_heads = false;  // a person seen from behind: no face to find
  MonitorConfig c = config(w, 0.0, false);
  BackgroundLearner learner(c.presence);
  learner.add(w.empty_disparity);
  const BackgroundModel bg = learner.finish();
  write_background(bg, out / "background.yml");
  const BackgroundModel back = read_background(out / "background.yml");  // read-back
  run(w, c, perception, out, back);
  const auto rows = read_status(out / "status.jsonl");
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));
  // The body's nearest point is nearer the hazard than the head centre, by up to a body radius.
  constexpr double kBodyRadius = 0.35;
  for (int i = 0; i < kFrames; ++i) {
    if (i >= kBlackFirst && i <= kBlackLast) continue;
    ASSERT_TRUE(rows[i].nearest) << "frame " << i << ": the person was not found";
    EXPECT_LE(*rows[i].nearest, true_distance(i) + kDistanceTol) << "frame " << i;
    EXPECT_GE(*rows[i].nearest, true_distance(i) - kBodyRadius) << "frame " << i;
    const SafetyState demand = classify_distance(c.zones, true_distance(i)).state;
    EXPECT_GE(strictness(*parse_safety_state(rows[i].state)), strictness(demand)) << "frame " << i;
  }
  fs::remove_all(out);
}

}  // namespace
}  // namespace headloc
