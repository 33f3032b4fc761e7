// Dynamic separation end to end (issue 15 item 4, "Done when"): a rendered approach (a person
// walks in at 1 m/s to 1.65 m from the hazard and back out, 10 frames a second) through a replay
// folder and the run loop, a real Modbus server, and mbpoll writing the robot's speed and
// heartbeat into holding registers 10 and 11 as a PLC would, between the frames. The speed steps
// from 0 to 1 m/s on the way in; on the way out the heartbeat stops changing. Every frame's state
// must be the stricter of the fixed zones and S_p computed here from the PLC's script; the status
// log, the event log and the metrics carry the terms. Perception is the renderer's ground truth
// (heads and disparity): this checks the monitor, not the vision.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "../common/command.h"
#include "walk_replay.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

constexpr int kFrames = 41;
constexpr int kSpeedStep = 12;         // the PLC reports 1 m/s from this frame on (0 before)
constexpr int kLastHeartbeat = 27;     // the heartbeat changes up to this frame, then stops
constexpr double kTimeout = 0.25;      // separation.speed_timeout_s
constexpr double kPeriodS = 0.1;       // 10 frames a second
constexpr double kDistanceTol = 0.03;  // m: the head centre against the renderer's feet
const cv::Point2d kHazardFloor(0.0, 2.0);

// The person's floor distance to the hazard: in from 3.65 m to 1.65 m, then out again.
double true_distance(int i) { return i <= 20 ? 3.65 - 0.1 * i : 1.65 + 0.1 * (i - 20); }
std::uint16_t plc_speed_mm_s(int i) { return i >= kSpeedStep ? 1000 : 0; }
int plc_heartbeat(int i) { return std::min(i, kLastHeartbeat); }
// The robot speed the frame must use: v_max once the heartbeat is unchanged for > kTimeout.
double expected_v_r(int i) {
  const bool stale = i > kLastHeartbeat && (i - kLastHeartbeat) * kPeriodS > kTimeout + 1e-9;
  return stale ? 1.5 : plc_speed_mm_s(i) / 1000.0;
}
// docs/safety.md's worked example, written out: v_h 1.6 m/s, the separation defaults.
double worked_s_p(double v_r) { return 1.6 * (0.25 + 0.3) + v_r * 0.25 + 0.25 * v_r / 1.5 + 1.0; }

fs::path temp_dir(const std::string& name) {
  return testing_scenes::fresh_temp_dir("headloc_separation", name);
}

struct Approach {
  fs::path dir;
  Rig rig;
  cv::Vec3d hazard_left;
  testing_walk::TruthPerception perception;
};

Approach render_approach() {
  Approach a;
  a.dir = temp_dir("replay");
  const SyntheticSceneOptions o = testing_scenes::walk_camera();
  a.hazard_left = testing_scenes::head_centre_at(o, kHazardFloor);
  const auto person_floor = [](int i) {
    return cv::Point2d(kHazardFloor.x, kHazardFloor.y + true_distance(i));
  };
  testing_walk::RecordedWalk r =
      testing_walk::record_walk(a.dir, o, {kFrames, person_floor, 300}, 100000000LL);
  a.rig = r.rig;
  a.perception = std::move(r.perception);
  return a;
}

MonitorConfig approach_config(const Approach& a) {
  MonitorConfig c = testing_walk::walk_config(a.dir, a.hazard_left,
                                              {{"approach", ZoneKind::kWarning, 3.3},
                                               {"near", ZoneKind::kSlow, 1.2},
                                               {"danger", ZoneKind::kStop, 0.8}});
  c.state_machine.hold_time_s = 0;  // the state is each frame's demand
  c.state_machine.restart_interlock = false;
  c.separation.emplace();
  c.separation->speed_timeout_s = kTimeout;
  return c;
}

// The PLC: writes speed and heartbeat in one function 16 request (registers 10 and 11).
void plc_write(int port, int frame) {
  const test::CommandResult r = test::run_shell(
      "mbpoll -m tcp -a 1 -t 4 -r 11 -1 -o 2 -p " + std::to_string(port) + " 127.0.0.1 " +
      std::to_string(plc_speed_mm_s(frame)) + " " + std::to_string(plc_heartbeat(frame)));
  EXPECT_EQ(r.status, 0) << "mbpoll for frame " << frame << ": " << r.output;
}

std::vector<Json> read_json_lines(const fs::path& p) {
  std::vector<Json> lines;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) lines.push_back(Json::parse(line));
  return lines;
}

TEST(SeparationRun, StopAtTheFormulasDistanceAsTheSpeedStepsAndVmaxWhenTheHeartbeatStops) {
  const Approach a = render_approach();
  const fs::path out = temp_dir("out");
  const MonitorConfig c = approach_config(a);
  Monitor monitor(c, a.rig, std::nullopt);
  ModbusOptions mo;
  mo.port = 0;
  ModbusServer modbus(mo);
  ReplaySource source(a.dir);
  RunMetrics metrics;
  testing_walk::RunLogs logs(out);
  logs.outputs.modbus = &modbus;
  logs.outputs.metrics = &metrics;
  RunOptions ro;
  ro.lossless = true;
  // The PLC writes what frame n+1 reads after frame n's outputs (the run reads the registers at
  // the start of each frame); frame 0's before the run.
  plc_write(modbus.port(), 0);
  ro.on_step = [&](const MonitorStep&, const StereoFrame* frame) {
    if (!frame) return;
    const int n = std::stoi(frame->name);
    if (n + 1 < kFrames) plc_write(modbus.port(), n + 1);
  };
  testing_walk::TruthPerception perception = a.perception;
  const RunSummary summary = run_monitor(monitor, source, perception, logs.outputs, ro);
  EXPECT_EQ(summary.frames, static_cast<std::uint64_t>(kFrames));

  const std::vector<Json> rows = read_json_lines(out / "status.jsonl");
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames));
  int checked = 0;
  for (int i = 0; i < kFrames; ++i) {
    const Json& r = rows[i];
    ASSERT_TRUE(r["nearest_m"].is_number()) << "frame " << i << ": " << r.dump();
    const double measured = r["nearest_m"].get<double>();
    EXPECT_NEAR(measured, true_distance(i), kDistanceTol) << "frame " << i;
    ASSERT_TRUE(r.contains("separation")) << r.dump();
    const Json& sep = r["separation"];
    const double v_r = expected_v_r(i);
    EXPECT_NEAR(sep["v_r"].get<double>(), v_r, 1e-9) << "frame " << i;
    EXPECT_EQ(sep["v_r_reported"].get<bool>(), v_r != 1.5) << "frame " << i << ": " << sep.dump();
    EXPECT_NEAR(sep["v_h"].get<double>(), 1.6, 1e-9) << "frame " << i << ": walking at 1 m/s";
    const double s_p = worked_s_p(v_r);
    EXPECT_NEAR(sep["s_p"].get<double>(), s_p, 5e-4) << "frame " << i;  // 3 decimals
    // The expected state from the measured distance (3 decimals) and the formula: frames within
    // 2 mm of a boundary are left out (the rounding could decide them).
    const double d = measured - c.person_margin_m;
    bool near_boundary = false;
    for (const double b : {s_p, s_p + c.separation->slow_margin_m, 3.3, 1.2, 0.8})
      near_boundary = near_boundary || std::abs(d - b) < 0.002;
    if (near_boundary) continue;
    const SafetyState sep_demand = d < s_p                                 ? SafetyState::kStop
                                   : d < s_p + c.separation->slow_margin_m ? SafetyState::kSlow
                                                                           : SafetyState::kClear;
    const SafetyState expected = stricter(classify_distance(c.zones, d).state, sep_demand);
    EXPECT_EQ(r["state"].get<std::string>(), to_string(expected))
        << "frame " << i << " at " << measured << " m, v_r " << v_r << ", S_p " << s_p;
    ++checked;
  }
  EXPECT_GE(checked, kFrames - 3);
  // The speed step: SLOW on the frame before (2.55 m: S_p(0) 1.88 + 0.3 < 2.55 < S_p(0) + 0.8),
  // STOP on the frame whose reading is 1 m/s (2.45 m < S_p(1) 2.297 + 0.3): within one frame.
  EXPECT_EQ(rows[kSpeedStep - 1]["state"], "SLOW");
  EXPECT_EQ(rows[kSpeedStep]["state"], "STOP");
  // The heartbeat stopped: 2.65 and 2.75 m are STOP only with v_max (S_p 2.505 m + 0.3); with the
  // reported 1 m/s they would be SLOW. The fixed zones still decide beyond S_p + slow_margin_m
  // (3.45 m, frame 38: 3.15 m with the margin, beyond S_p(v_max) + 0.5 m, inside the 3.3 m disc).
  for (const int i : {30, 31}) {
    EXPECT_EQ(rows[i]["state"], "STOP") << rows[i].dump();
    EXPECT_NE(rows[i]["separation"]["v_r_why"].get<std::string>().find("heartbeat unchanged"),
              std::string::npos);
  }
  EXPECT_EQ(rows[36]["state"], "SLOW");  // 2.95 m with the margin < 2.505 + 0.5
  EXPECT_EQ(rows[38]["state"], "WARNING") << rows[38].dump();  // 3.45 m: the fixed warning disc

  // The event log says when the robot speed was reported and when it went stale.
  std::vector<std::pair<std::string, bool>> robot_events;
  for (const Json& e : read_json_lines(out / "events.jsonl"))
    if (e["event"] == "robot_speed")
      robot_events.emplace_back(e["frame"].get<std::string>(), e["reported"].get<bool>());
  const std::vector<std::pair<std::string, bool>> expected_events = {{"0000", true},
                                                                     {"0030", false}};
  EXPECT_EQ(robot_events, expected_events);
  // The metrics: the last frame's terms and the frames judged with v_max.
  const Json m = Json::parse(metrics_json(metrics.snapshot()));
  ASSERT_TRUE(m.contains("separation")) << m.dump();
  EXPECT_EQ(m["separation"]["v_r_unreported_frames"], kFrames - 30);
  EXPECT_NEAR(m["separation"]["s_p"].get<double>(), worked_s_p(1.5), 5e-4);
  EXPECT_EQ(modbus.stats().robot_writes, static_cast<std::uint64_t>(kFrames));
  fs::remove_all(out);
  fs::remove_all(a.dir);
}

}  // namespace
}  // namespace headloc
