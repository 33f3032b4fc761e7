// The ISO/TS 15066 protective separation distance (headloc/monitor/separation.h): the worked
// example of docs/safety.md, the robot speed from a PLC's registers going stale, the demands; the
// config's `separation` section; and the monitor's per-frame demand on a synthetic approach (the
// robot speed stepping from 0 to 1 m/s, the heartbeat going stale, the fixed zones still holding).
// The run loop with a real Modbus client and a rendered cell: separation_run_test.cc.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <sstream>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/separation.h"
#include "test_cell.h"

namespace headloc {
namespace {

constexpr double kTol = 1e-9;

TEST(Separation, WorkedExampleOfSafetyMd) {
  const SeparationOptions o;  // the defaults are the example's figures
  // Robot at 1.0 m/s, person not tracked (1.6 m/s).
  const SeparationTerms t = protective_separation(o, std::nullopt, 1.0);
  EXPECT_NEAR(t.s_h, 1.6 * (0.25 + 0.3), kTol);  // 0.88
  EXPECT_NEAR(t.s_r, 1.0 * 0.25, kTol);          // 0.25
  EXPECT_NEAR(t.s_s, 0.25 * 1.0 / 1.5, kTol);    // 0.1667
  EXPECT_NEAR(t.c + t.z_d + t.z_r, 0.85 + 0.1 + 0.05, kTol);
  EXPECT_NEAR(t.s_p, 0.88 + 0.25 + 0.25 / 1.5 + 1.0, kTol);  // 2.2967 m
  // Robot standing: the person's own approach and the margins remain.
  EXPECT_NEAR(protective_separation(o, std::nullopt, 0.0).s_p, 1.88, kTol);
  // At the maximum speed (also what a stale speed gives).
  EXPECT_NEAR(protective_separation(o, std::nullopt, 1.5).s_p, 0.88 + 0.375 + 0.25 + 1.0, kTol);
  std::ostringstream os;
  os << t;
  EXPECT_EQ(os.str(),
            "S_p 2.297 m = S_h 0.880 + S_r 0.250 + S_s 0.167 + C 0.850 + Z_d 0.100 + Z_r 0.050 "
            "(v_h 1.600 m/s, v_r 1.000 m/s)");
}

TEST(Separation, PersonSpeedOnlyRaisesTheFloorAndRobotSpeedIsClamped) {
  SeparationOptions o;
  EXPECT_NEAR(protective_separation(o, 0.5, 0).v_h, 1.6, kTol);   // below the floor
  EXPECT_NEAR(protective_separation(o, -1.0, 0).v_h, 1.6, kTol);  // moving away
  EXPECT_NEAR(protective_separation(o, 2.2, 0).v_h, 2.2, kTol);   // running
  o.min_person_speed_mps = 0;
  EXPECT_NEAR(protective_separation(o, 0.5, 0).v_h, 0.5, kTol);
  EXPECT_NEAR(protective_separation(o, std::nullopt, 0).v_h, 0.0, kTol);
  EXPECT_NEAR(protective_separation(o, 0, 7.0).v_r, 1.5, kTol);
  EXPECT_NEAR(protective_separation(o, 0, -1.0).v_r, 1.5, kTol);
  EXPECT_NEAR(protective_separation(o, 0, std::nan("")).v_r, 1.5, kTol);
}

TEST(Separation, DemandsAroundTheDistance) {
  const SeparationOptions o;
  const SeparationTerms t = protective_separation(o, std::nullopt, 1.0);
  EXPECT_EQ(separation_demand(o, t, t.s_p - 0.001), SeparationDemand::kStop);
  EXPECT_EQ(separation_demand(o, t, t.s_p + 0.001), SeparationDemand::kSlow);
  EXPECT_EQ(separation_demand(o, t, t.s_p + o.slow_margin_m - 0.001), SeparationDemand::kSlow);
  EXPECT_EQ(separation_demand(o, t, t.s_p + o.slow_margin_m + 0.001), SeparationDemand::kNone);
  EXPECT_EQ(separation_demand(o, t, std::nan("")), SeparationDemand::kStop);
  EXPECT_EQ(separation_demand(o, t, std::numeric_limits<double>::infinity()),
            SeparationDemand::kNone);
}

TEST(Separation, RobotSpeedFromThePlcGoesStaleToTheMaximum) {
  const SeparationOptions o;
  RobotSpeedWatch w(o);
  EXPECT_FALSE(w.speed(0).reported);
  EXPECT_NEAR(w.speed(0).mps, 1.5, kTol);
  EXPECT_EQ(w.speed(0).why, "no robot speed read yet");
  // The speed steps from 0 to 1 m/s with the heartbeat counting.
  w.update(0, 1, 0.00);
  EXPECT_TRUE(w.speed(0.05).reported);
  EXPECT_NEAR(w.speed(0.05).mps, 0.0, kTol);
  w.update(1000, 2, 0.10);
  EXPECT_NEAR(w.speed(0.15).mps, 1.0, kTol);
  // The PLC keeps writing the speed but its heartbeat stops: stale after speed_timeout_s.
  w.update(1000, 2, 0.20);
  w.update(1000, 2, 0.29);
  EXPECT_TRUE(w.speed(0.30).reported);
  const RobotSpeedWatch::Speed stale = w.speed(0.31);
  EXPECT_FALSE(stale.reported);
  EXPECT_NEAR(stale.mps, 1.5, kTol);
  EXPECT_NE(stale.why.find("heartbeat unchanged for 0.210 s"), std::string::npos) << stale.why;
  // It beats again: reported again.
  w.update(800, 3, 0.40);
  EXPECT_NEAR(w.speed(0.41).mps, 0.8, kTol);
  // A speed above the maximum (a wrong register or unit) is not believed.
  w.update(2500, 4, 0.50);
  EXPECT_FALSE(w.speed(0.51).reported);
  EXPECT_NEAR(w.speed(0.51).mps, 1.5, kTol);
}

TEST(Separation, OptionsNameTheBadField) {
  SeparationOptions o;
  o.reaction_time_s = 0;
  try {
    o.validate();
    ADD_FAILURE() << "expected an OptionError";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("separation.reaction_time_s"), std::string::npos)
        << e.what();
  }
  o = SeparationOptions{};
  o.robot_max_speed_mps = std::nan("");
  EXPECT_THROW(o.validate(), OptionError);
  o = SeparationOptions{};
  o.slow_margin_m = -0.1;
  EXPECT_THROW(RobotSpeedWatch{o}, OptionError);
}

// ---- The config's separation section ----

std::string error_of(const std::string& yaml) {
  try {
    parse_monitor_config(yaml, "cell.yml");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

const std::string kCell =
    "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n";

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

TEST(SeparationConfig, AbsentIsOffAndAnEmptySectionIsOnWithTheDefaults) {
  EXPECT_FALSE(parse_monitor_config(kCell, "cell.yml").separation);
  const MonitorConfig on = parse_monitor_config(kCell + "separation: {}\n", "cell.yml");
  ASSERT_TRUE(on.separation);
  EXPECT_TRUE(on.separation->enabled);
  EXPECT_EQ(on.separation->robot_max_speed_mps, SeparationOptions{}.robot_max_speed_mps);
  const MonitorConfig set = parse_monitor_config(kCell +
                                                     "separation:\n"
                                                     "  enabled: false\n"
                                                     "  min_person_speed_mps: 2.0\n"
                                                     "  reaction_time_s: 0.3\n"
                                                     "  stopping_time_s: 0.4\n"
                                                     "  stopping_distance_m: 0.35\n"
                                                     "  robot_max_speed_mps: 2.5\n"
                                                     "  intrusion_m: 0.2\n"
                                                     "  sensor_uncertainty_m: 0.15\n"
                                                     "  robot_uncertainty_m: 0.02\n"
                                                     "  slow_margin_m: 0.8\n"
                                                     "  speed_timeout_s: 0.5\n",
                                                 "cell.yml");
  ASSERT_TRUE(set.separation);
  const SeparationOptions& o = *set.separation;
  EXPECT_FALSE(o.enabled);
  EXPECT_EQ(o.min_person_speed_mps, 2.0);
  EXPECT_EQ(o.reaction_time_s, 0.3);
  EXPECT_EQ(o.stopping_time_s, 0.4);
  EXPECT_EQ(o.stopping_distance_m, 0.35);
  EXPECT_EQ(o.robot_max_speed_mps, 2.5);
  EXPECT_EQ(o.intrusion_m, 0.2);
  EXPECT_EQ(o.sensor_uncertainty_m, 0.15);
  EXPECT_EQ(o.robot_uncertainty_m, 0.02);
  EXPECT_EQ(o.slow_margin_m, 0.8);
  EXPECT_EQ(o.speed_timeout_s, 0.5);
}

TEST(SeparationConfig, MalformedValuesNameTheKey) {
  EXPECT_CONTAINS(error_of(kCell + "separation: {reaction_time_s: 0}\n"),
                  "separation.reaction_time_s = 0");
  EXPECT_CONTAINS(error_of(kCell + "separation: {speed_timeout_s: fast}\n"),
                  "separation.speed_timeout_s = fast (line 4): expected a number");
  EXPECT_CONTAINS(error_of(kCell + "separation: {robot_max_speed_mps: 0}\n"),
                  "separation.robot_max_speed_mps");
  EXPECT_CONTAINS(error_of(kCell + "separation: {slow_margin_m: -0.5}\n"),
                  "separation.slow_margin_m");
  EXPECT_CONTAINS(error_of(kCell + "separation: {robot_max_speed_mps: 01}\n"), "leading zero");
  EXPECT_CONTAINS(error_of(kCell + "separation: {enabled: maybe}\n"),
                  "separation.enabled = maybe (line 4): expected true or false");
  EXPECT_CONTAINS(error_of(kCell + "separation: {robot_speed: 1}\n"),
                  "unknown key 'separation.robot_speed'");
  EXPECT_CONTAINS(error_of(kCell + "separation: [1, 2]\n"), "separation = [1, 2]");
  EXPECT_CONTAINS(error_of(kCell + "separation: {slow_margin_m: 1, slow_margin_m: 2}\n"),
                  "duplicate key 'separation.slow_margin_m'");
  // T_r includes the monitor's own response time (iso13855.monitor_response_time_ms, 120 ms).
  EXPECT_CONTAINS(error_of(kCell + "separation: {reaction_time_s: 0.1}\n"),
                  "separation.reaction_time_s = 0.100000: expected at least "
                  "iso13855.monitor_response_time_ms (0.120000 s)");
  EXPECT_EQ(error_of(kCell + "separation: {reaction_time_s: 0.12}\n"), "");
}

// ---- The monitor's per-frame demand ----

// The floor 2 m below the camera, the hazard on it 3 m ahead; fixed discs warning 3.5 m, slow
// 1.2 m, stop 0.8 m; no hold and no interlock (the state is the demand of each frame); the
// separation's defaults (the worked example) with a robot heartbeat timeout of 0.25 s.
MonitorConfig approach_config() {
  MonitorConfig c;
  c.hazard_left = {0, 1.0, 3.0};
  c.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
  c.zones = {{"approach", ZoneKind::kWarning, 3.5},
             {"near", ZoneKind::kSlow, 1.2},
             {"danger", ZoneKind::kStop, 0.8}};
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  testing_cell::allow_slow_frames(c.faults);
  c.tracking.gate_m = 3.0;
  c.separation.emplace();
  c.separation->speed_timeout_s = 0.25;
  return c;
}

// The worked example's S_p, written out here (not through protective_separation): the person
// untracked or slower than 1.6 m/s, the robot at v_r m/s.
double worked_s_p(double v_r) { return 1.6 * (0.25 + 0.3) + v_r * 0.25 + 0.25 * v_r / 1.5 + 1.0; }

// What a frame must demand: the stricter of the fixed discs and the separation, both taking the
// person person_margin_m nearer than measured.
SafetyState expected_state(const MonitorConfig& c, double distance_m, double s_p) {
  const double d = distance_m - c.person_margin_m;
  const SafetyState zones = classify_distance(c.zones, d).state;
  const SafetyState separation = d < s_p                                 ? SafetyState::kStop
                                 : d < s_p + c.separation->slow_margin_m ? SafetyState::kSlow
                                                                         : SafetyState::kClear;
  return stricter(zones, separation);
}

// One step with one head at floor distance d from the hazard (straight ahead, 1.75 m above the
// floor), on a fresh random 64x48 pair.
MonitorStep step_at(Monitor& monitor, cv::RNG& rng, double d, double t) {
  const StereoFrame f = testing_cell::noise_pair(rng, {64, 48}, std::to_string(t));
  PerceptionResult p;
  p.heads.push_back({cv::Vec3d(0, 0.25, 3.0 + d), cv::Rect(10, 10, 8, 8), 1.0});
  return monitor.step(f, &p, "", steady_now_ns(), t);
}

Rig approach_rig() { return make_rectified_rig({64, 48}, 60, {32, 24}, 0.1); }

// A person walks in at 1 m/s (2 cm per 20 ms frame). The PLC's speed steps from 0 to 1 m/s when
// the person is 2.44 m from the hazard (2.14 m with the margin: beyond S_p(0) = 1.88 m, inside
// S_p(1 m/s) = 2.297 m): that very frame is STOP, the one before SLOW. With the robot at 1 m/s all
// along, STOP comes on the first frame nearer than S_p + margin = 2.597 m. Every frame is the
// stricter of the fixed zones and the formula.
TEST(SeparationMonitor, StopAtTheFormulasDistanceWithinOneFrameAsTheSpeedSteps) {
  const MonitorConfig c = approach_config();
  const double step_at_m = 2.44;
  for (const bool moving_from_start : {false, true}) {
    Monitor monitor(c, approach_rig(), std::nullopt);
    ASSERT_TRUE(monitor.separation_enabled());
    cv::RNG rng(7);
    std::optional<int> first_stop, speed_step;
    double first_stop_m = 0, before_stop_m = 0;
    for (int i = 0; i <= 100; ++i) {
      const double t = 0.02 * i;
      const double d = 3.6 - 0.02 * i;
      const bool moving = moving_from_start || d < step_at_m + 1e-9;
      if (moving && !speed_step) speed_step = i;
      monitor.robot_speed_reading(moving ? 1000 : 0, static_cast<std::uint16_t>(i), t);
      const MonitorStep s = step_at(monitor, rng, d, t);
      ASSERT_TRUE(s.faults.empty()) << s.faults.front();
      ASSERT_TRUE(s.separation);
      const SeparationStatus& sep = *s.separation;
      EXPECT_TRUE(sep.robot.reported) << sep.robot.why;
      EXPECT_NEAR(sep.terms.v_r, moving ? 1.0 : 0.0, kTol);
      EXPECT_NEAR(sep.terms.v_h, 1.6, kTol) << "frame " << i;  // walking at 1 m/s: the floor
      EXPECT_NEAR(sep.terms.s_p, worked_s_p(moving ? 1.0 : 0.0), kTol);
      ASSERT_TRUE(sep.distance_m);
      EXPECT_NEAR(*sep.distance_m, d, 1e-9);
      EXPECT_EQ(s.state, expected_state(c, d, worked_s_p(moving ? 1.0 : 0.0)))
          << "frame " << i << " at " << d << " m, robot " << (moving ? 1.0 : 0.0) << " m/s";
      if (s.state == SafetyState::kStop && !first_stop) {
        first_stop = i;
        first_stop_m = d;
        EXPECT_CONTAINS(s.transition ? s.transition->reason : "",
                        "nearer than S_p (separation: S_p");
      } else if (!first_stop) {
        before_stop_m = d;
      }
      if (i > 20) {  // the track is confirmed and its velocity has settled
        ASSERT_TRUE(sep.person_speed_mps) << "frame " << i;
        EXPECT_NEAR(*sep.person_speed_mps, 1.0, 0.1) << "frame " << i;
      }
    }
    ASSERT_TRUE(first_stop);
    if (moving_from_start) {
      // The first frame nearer than S_p(1 m/s) + margin, the previous one not: within one frame.
      const double stop_m = worked_s_p(1.0) + c.person_margin_m;
      EXPECT_LT(first_stop_m, stop_m);
      EXPECT_GE(before_stop_m, stop_m);
      EXPECT_LE(stop_m - first_stop_m, 0.02 + 1e-9);
    } else {
      EXPECT_EQ(*first_stop, *speed_step) << "STOP on the frame the speed stepped";
      EXPECT_NEAR(first_stop_m, step_at_m, 1e-9);
    }
  }
}

// The person stands 2.75 m from the hazard (2.45 m with the margin): with the robot reported at
// 1 m/s that is SLOW (S_p 2.297 m + 0.5 m); the PLC's heartbeat stops, and on the first frame more
// than speed_timeout_s after its last change v_r is v_max (1.5 m/s, S_p 2.505 m): STOP. It beats
// again: SLOW. Stale, the fixed zones still hold: 3.5 m away (3.2 m, beyond S_p + 0.5 m) the
// warning disc gives WARNING, not CLEAR.
TEST(SeparationMonitor, AStaleHeartbeatMeansTheMaximumSpeedAndTheFixedZonesStillHold) {
  const MonitorConfig c = approach_config();
  Monitor monitor(c, approach_rig(), std::nullopt);
  cv::RNG rng(9);
  std::uint16_t heartbeat = 100;
  int stale_frames = 0;
  for (int i = 0; i < 40; ++i) {
    const double t = 0.1 * i;
    // The heartbeat changes on frames 0..9 and 20..29, stops on 10..19 and 30..39.
    const bool beating = (i / 10) % 2 == 0;
    if (beating) ++heartbeat;
    monitor.robot_speed_reading(1000, heartbeat, t);
    const double d = i < 30 ? 2.75 : 3.5;
    const MonitorStep s = step_at(monitor, rng, d, t);
    ASSERT_TRUE(s.separation);
    const SeparationStatus& sep = *s.separation;
    // The last change was on frame 9 (or 29); frames 10, 11 are 0.1, 0.2 s after it, 12 is 0.3 s.
    const bool stale = !beating && i % 10 >= 2;
    EXPECT_EQ(sep.robot.reported, !stale) << "frame " << i << ": " << sep.robot.why;
    EXPECT_NEAR(sep.terms.v_r, stale ? 1.5 : 1.0, kTol) << "frame " << i;
    const double s_p = worked_s_p(stale ? 1.5 : 1.0);
    EXPECT_NEAR(sep.terms.s_p, s_p, kTol);
    EXPECT_EQ(s.state, expected_state(c, d, s_p)) << "frame " << i;
    if (stale) {
      ++stale_frames;
      EXPECT_CONTAINS(sep.robot.why, "robot speed stale: heartbeat unchanged for");
    }
    if (i < 30) {
      EXPECT_EQ(s.state, stale ? SafetyState::kStop : SafetyState::kSlow) << "frame " << i;
    } else {
      EXPECT_EQ(sep.demand, SeparationDemand::kNone);
      EXPECT_EQ(s.state, SafetyState::kWarning) << "frame " << i << ": the fixed warning zone";
    }
  }
  EXPECT_EQ(stale_frames, 16);
}

// Never laxer than the fixed zones: with a fixed stop zone wider than S_p, a person inside it is
// STOP although the separation demands only SLOW (robot reported standing). Without any robot
// reading (no PLC), v_r is v_max. With `enabled: false` the monitor has no separation at all.
TEST(SeparationMonitor, TheFixedZonesAreNeverRelaxedAndNoReadingIsTheMaximumSpeed) {
  MonitorConfig c = approach_config();
  c.zones = {{"approach", ZoneKind::kWarning, 3.5}, {"danger", ZoneKind::kStop, 2.5}};
  {
    Monitor monitor(c, approach_rig(), std::nullopt);
    cv::RNG rng(11);
    MonitorStep s;
    for (int i = 0; i < 3; ++i) {
      monitor.robot_speed_reading(0, static_cast<std::uint16_t>(i), 0.1 * i);
      s = step_at(monitor, rng, 2.6, 0.1 * i);  // 2.3 m with the margin: inside 2.5 m
    }
    ASSERT_TRUE(s.separation);
    EXPECT_EQ(s.separation->demand, SeparationDemand::kSlow);  // 2.3 < S_p(0) 1.88 + 0.5
    EXPECT_EQ(s.state, SafetyState::kStop);
    EXPECT_EQ(s.people.at(0).zone, "danger");
  }
  {
    Monitor monitor(c, approach_rig(), std::nullopt);
    cv::RNG rng(12);
    const MonitorStep s = step_at(monitor, rng, 3.2, 0.0);
    ASSERT_TRUE(s.separation);
    EXPECT_FALSE(s.separation->robot.reported);
    EXPECT_EQ(s.separation->robot.why, "no robot speed read yet");
    EXPECT_NEAR(s.separation->terms.s_p, worked_s_p(1.5), kTol);
    EXPECT_EQ(s.state, SafetyState::kSlow);  // 2.9 m < S_p(v_max) 2.505 + 0.5
  }
  c.separation->enabled = false;
  Monitor off(c, approach_rig(), std::nullopt);
  EXPECT_FALSE(off.separation_enabled());
  cv::RNG rng(13);
  off.robot_speed_reading(0, 1, 0);
  const MonitorStep s = step_at(off, rng, 3.2, 0.0);
  EXPECT_FALSE(s.separation);
  EXPECT_EQ(s.state, SafetyState::kWarning);  // the fixed zones alone
  EXPECT_EQ(status_line(s).find("separation"), std::string::npos);
}

// A person running at the hazard at 2.5 m/s is faster than the 1.6 m/s floor: their tracked
// speed is v_h, and S_p grows by (2.5 - 1.6) x (T_r + T_s). Walking away, v_h is the floor.
TEST(SeparationMonitor, ATrackedRunnerEnlargesSp) {
  const MonitorConfig c = approach_config();
  for (const double v : {2.5, -1.0}) {
    Monitor monitor(c, approach_rig(), std::nullopt);
    cv::RNG rng(15);
    MonitorStep s;
    for (int i = 0; i < 40; ++i) {
      monitor.robot_speed_reading(0, static_cast<std::uint16_t>(i), 0.02 * i);
      s = step_at(monitor, rng, 4.5 - v * 0.02 * i, 0.02 * i);
    }
    ASSERT_TRUE(s.separation);
    ASSERT_TRUE(s.separation->person_speed_mps);
    EXPECT_NEAR(*s.separation->person_speed_mps, v, 0.1);
    const double v_h = std::max(v, 1.6);
    EXPECT_NEAR(s.separation->terms.v_h,
                *s.separation->person_speed_mps > 1.6 ? *s.separation->person_speed_mps : 1.6,
                kTol);
    EXPECT_NEAR(s.separation->terms.s_p, v_h * 0.55 + 1.0, 0.1 * 0.55);
  }
}

// The status line carries the terms after the documented fields, and the event log says when
// the robot speed stops and starts being reported.
TEST(SeparationMonitor, TheTermsGoToTheStatusLine) {
  const MonitorConfig c = approach_config();
  Monitor monitor(c, approach_rig(), std::nullopt);
  cv::RNG rng(17);
  monitor.robot_speed_reading(1000, 1, 0.0);
  MonitorStep s = step_at(monitor, rng, 2.5, 0.0);
  s.frame = "0007";
  EXPECT_EQ(status_line(s),
            "{\"frame\": \"0007\", \"state\": \"STOP\", \"nearest_m\": 2.5, \"faults\": [], "
            "\"separation\": {\"s_p\": 2.297, \"s_h\": 0.88, \"s_r\": 0.25, \"s_s\": 0.167, "
            "\"c\": 0.85, \"z_d\": 0.1, \"z_r\": 0.05, \"v_h\": 1.6, \"v_r\": 1.0, "
            "\"v_r_reported\": true, \"v_r_why\": \"\", \"person_speed_mps\": null, "
            "\"distance_m\": 2.5, \"person_margin_m\": 0.3, \"track\": 1, \"demand\": \"STOP\"}}");
}

}  // namespace
}  // namespace headloc
