// Machine volumes end to end (machine_volumes.h): rendered families (lib/testing
// sequence_families.h) through a replay folder and the real run loop (run_monitor, lossless, the
// replay clock, resets at replay frames as --replay-reset-at asks them), with the renderer's ideal
// disparity as the pipeline's output (this checks the monitor, not the vision), presence only (no
// heads: the latch, not the head locator, must keep people visible).
//  - machine_parts: a 0.35 m box sweeping +-0.5 m past the hazard. Without a volume it is a
//    person-sized intrusion in the stop zone (STOP); with one drawn from its sweep plus a margin,
//    and the operator's resets, no STOP after the restart.
//  - walkin: a person walks to 0.4 m from the hazard, into the volume's footprint, and out. The
//    states with the volume are never less strict than without it, nor than the truth demands;
//    the person latches the volume suspect. (The family child, 1.15 m tall, would be the test of a
//    person below the volume's top, but presence alone does not see it at all, volume or not: its
//    blob is under presence.min_volume_m3. The monitor-step unit tests cover that case.)
// The volume is the one an integrator would draw from the part's sweep: x 0.5 +- 0.175 m around
// the hazard, y 0.3 +- 0.175 m, 1.3 m high, plus 0.15 m on every side and on top.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>

#include "../common/temp_dir.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/runner.h"
#include "headloc/testing/sequence_families.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

const MachineVolume kPartVolume{"part", {-0.825, 0.825, -0.025, 0.625}, 0.0, 1.45};
constexpr int kRestartFrame = 12;  // the second reset: after the start-up hold (0.3 s)

fs::path temp_dir(const std::string& name) {
  return test::process_temp_dir("headloc_mvol_" + name);
}

class TruthDisparity : public PerceptionPipeline {
 public:
  std::map<std::string, cv::Mat> disparity;
  PerceptionResult process(const StereoFrame& frame, const SearchPlan&) override {
    PerceptionResult r;
    r.disparity = disparity.at(frame.name);
    return r;
  }
  std::string describe() const override { return "ground-truth disparity"; }
};

struct Rendered {
  fs::path dir;
  Rig rig;
  cv::Vec3d hazard_left;
  TruthDisparity perception;
  BackgroundModel background;
  std::vector<std::optional<double>> nearest_m;  // truth: the nearest body part, per frame
};

Rendered render(const std::string& family, double seconds) {
  Rendered out;
  out.dir = temp_dir(family);
  const SyntheticTextures textures =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  SequenceOptions o;
  o.family = family;
  o.seed = 2;
  o.seconds = seconds;
  o.image_size = {320, 240};
  SequenceOptions e = o;
  e.empty = true;
  e.seconds = 1;
  const SequenceRenderer empty(e, textures);
  BackgroundLearner learner;
  learner.add(empty.render(0).scene.disparity);
  out.background = learner.finish();
  const SequenceRenderer r(o, textures);
  out.rig = r.rig();
  out.hazard_left = r.hazard_left();
  ReplayRecorder rec(out.dir);
  for (int i = 0; i < r.frames(); ++i) {
    const SequenceFrame f = r.render(i);
    StereoFrame frame;
    frame.left = f.left;
    frame.right = f.right;
    frame.t_left_ns = frame.t_right_ns = 1'000'000'000LL + i * 33'333'333LL;
    const std::string name = rec.write(frame);
    out.perception.disparity[name] = f.scene.disparity;
    std::optional<double> nearest;
    for (const auto& d : f.distances_m)
      if (d && (!nearest || *d < *nearest)) nearest = d;
    out.nearest_m.push_back(nearest);
  }
  return out;
}

MonitorConfig config(const Rendered& r, bool volume) {
  MonitorConfig c;
  c.file = r.dir / "cell.yml";
  c.hazard_left = r.hazard_left;
  c.zones = {{"approach", ZoneKind::kWarning, 3.0},
             {"near", ZoneKind::kSlow, 2.2},
             {"danger", ZoneKind::kStop, 1.6}};  // scripts/sequences.sh's
  c.state_machine.hold_time_s = 0.3;
  c.state_machine.restart_interlock = true;
  c.presence.learn_frames = 1;
  if (volume) c.machine_volumes = {kPartVolume};
  return c;
}

struct RunResult {
  std::vector<SafetyState> states;
  std::string events;
};

RunResult run(const Rendered& r, bool volume, const std::string& name) {
  const fs::path out = temp_dir(name);
  Monitor monitor(config(r, volume), r.rig, r.background);
  ReplaySource source(r.dir);
  RunResult result;
  {
    JsonLinesFile status(out / "status.jsonl", true);
    EventLog events(out / "events.jsonl");
    MonitorOutputs outputs;
    outputs.status_log = &status;
    outputs.events = &events;
    RunOptions ro;
    ro.lossless = true;
    ro.replay_budget_ms = 33;
    ro.replay_reset_frames = {0, kRestartFrame};
    TruthDisparity perception = r.perception;
    ro.on_step = [&](const MonitorStep& s, const StereoFrame* f) {
      if (f) result.states.push_back(s.state);
    };
    run_monitor(monitor, source, perception, outputs, ro);
  }
  std::ifstream in(out / "events.jsonl");
  for (std::string line; std::getline(in, line);)
    for (const char* e : {"machine_volume_suspect", "machine_volume_cleared"})
      if (line.find(std::string("\"event\": \"") + e + "\"") != std::string::npos)
        result.events += std::string(e) + " ";
  fs::remove_all(out);
  return result;
}

TEST(MachineVolumesRun, TheMachinesOwnPartStopsNothingAfterTheResetsWithAVolume) {
  const Rendered r = render("machine_parts", 1.5);
  const RunResult plain = run(r, false, "parts_plain");
  const RunResult cut = run(r, true, "parts_cut");
  ASSERT_EQ(plain.states.size(), r.nearest_m.size());
  ASSERT_EQ(cut.states.size(), r.nearest_m.size());
  int plain_stops = 0;
  for (std::size_t i = kRestartFrame; i < r.nearest_m.size(); ++i) {
    EXPECT_FALSE(r.nearest_m[i]) << "nobody is in machine_parts";
    EXPECT_EQ(cut.states[i], SafetyState::kClear) << "frame " << i;
    plain_stops += commands_stop(plain.states[i]);
  }
  // Without the volume the part is a person-sized intrusion in the stop zone on every frame.
  EXPECT_EQ(plain_stops, static_cast<int>(r.nearest_m.size()) - kRestartFrame);
  EXPECT_EQ(cut.events, "machine_volume_suspect machine_volume_cleared ");
}

TEST(MachineVolumesRun, APersonWalkingThroughTheVolumeIsNeverLessStrictThanWithout) {
  const Rendered r = render("walkin", 2.0);
  const RunResult plain = run(r, false, "child_plain");
  const RunResult cut = run(r, true, "child_cut");
  const std::vector<Zone> zones = config(r, false).zones;
  ASSERT_EQ(plain.states.size(), r.nearest_m.size());
  ASSERT_EQ(cut.states.size(), r.nearest_m.size());
  bool stopped = false;
  for (std::size_t i = 0; i < r.nearest_m.size(); ++i) {
    EXPECT_GE(strictness(cut.states[i]), strictness(plain.states[i])) << "frame " << i;
    // What the truth demands, with the allowed one-frame lag.
    const auto demand = [&](std::size_t k) {
      return r.nearest_m[k] ? classify_distance(zones, *r.nearest_m[k]).state : SafetyState::kClear;
    };
    const SafetyState d =
        i == 0 ? demand(0)
               : (strictness(demand(i)) < strictness(demand(i - 1)) ? demand(i) : demand(i - 1));
    EXPECT_GE(strictness(cut.states[i]), strictness(d)) << "frame " << i;
    stopped = stopped || (cut.states[i] == SafetyState::kStop && i > kRestartFrame);
  }
  EXPECT_TRUE(stopped);
  // Cleared by the reset at frame 0 while the person was still far out, then latched by them.
  EXPECT_EQ(cut.events, "machine_volume_suspect machine_volume_cleared machine_volume_suspect ");
}

}  // namespace
}  // namespace headloc
