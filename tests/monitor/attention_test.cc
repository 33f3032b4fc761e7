// Attention (attention.h): the face direction by DESIGN.md's convention, the judgement of a track,
// the zone rule (only ever stricter), and the monitor stepped frame by frame with a person who
// faces the hazard and one who faces away (status line, MQTT payload, events, Modbus snapshot
// count).
#include "headloc/monitor/attention.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/runner.h"
#include "test_cell.h"

namespace headloc {
namespace {

constexpr double kTol = 1e-9;
constexpr double kDt = 1.0 / 15.0;

#define EXPECT_CONTAINS(text, part)                          \
  EXPECT_NE(std::string(text).find(part), std::string::npos) \
      << "missing '" << (part) << "' in: " << (text)

const cv::Vec3d kUp(0, -1, 0);  // the floor normal of a level camera (y down)

TEST(AttentionGeometry, FaceDirectionFollowsTheDesignConvention) {
  const cv::Vec3d ahead(0, 0, 3);  // a person straight ahead of the camera
  auto face = [&](double yaw, double pitch) {
    return *face_direction_left(ahead, yaw, pitch, kUp);
  };
  // yaw 0: looking at the camera; + yaw: turned towards the camera's +x; + pitch: looking up.
  EXPECT_LT(cv::norm(face(0, 0) - cv::Vec3d(0, 0, -1)), kTol);
  EXPECT_LT(cv::norm(face(90, 0) - cv::Vec3d(1, 0, 0)), kTol);
  EXPECT_LT(cv::norm(face(-90, 0) - cv::Vec3d(-1, 0, 0)), kTol);
  EXPECT_LT(cv::norm(face(180, 0) - cv::Vec3d(0, 0, 1)), kTol);  // back to the camera
  EXPECT_LT(cv::norm(face(0, 90) - kUp), kTol);
  EXPECT_NEAR(cv::norm(face(37, -21)), 1.0, kTol);
  // Relative to the line of sight: a person to the camera's right looking at it has yaw 0.
  const cv::Vec3d right(2, 0, 2);
  const cv::Vec3d f = *face_direction_left(right, 0, 0, kUp);
  EXPECT_LT(cv::norm(f + right / cv::norm(right)), kTol);
  EXPECT_FALSE(face_direction_left({0, 0, 0}, 0, 0, kUp));
  EXPECT_FALSE(face_direction_left({0, 2, 0}, 0, 0, kUp));  // straight below: no horizontal
}

// The yaw (pitch 0) that makes a head at p face the hazard, found by search over the convention.
double yaw_facing(const cv::Vec3d& p, const cv::Vec3d& hazard) {
  double best = 0, best_angle = 1e9;
  for (double yaw = -180; yaw < 180; yaw += 0.25) {
    const cv::Vec3d f = *face_direction_left(p, yaw, 0, kUp);
    const cv::Vec3d d = (hazard - p) / cv::norm(hazard - p);
    const double a = std::acos(std::clamp(f.dot(d), -1.0, 1.0));
    if (a < best_angle) {
      best_angle = a;
      best = yaw;
    }
  }
  return best;
}

Track track_with_pose(const cv::Vec3d& p, double yaw, double sigma_deg) {
  Track t;
  t.id = 1;
  t.x.head<3>() = Eigen::Vector3d(p[0], p[1], p[2]);
  TrackPose pose;
  for (int a = 0; a < 3; ++a) pose.P[a] = Eigen::Vector2d(sigma_deg * sigma_deg, 1).asDiagonal();
  pose.x[0](0) = yaw;
  t.pose = pose;
  return t;
}

TEST(AttentionGeometry, JudgementIsFacingAwayOrUnknown) {
  AttentionOptions o;
  o.pose_model = "p.yml";
  const cv::Vec3d hazard(0, 0.5, 3), p(1.5, 0, 3);  // the hazard to the person's left on the image
  const double yaw = yaw_facing(p, hazard);
  const Track facing_track = track_with_pose(p, yaw, 5);
  const PersonAttention facing = judge_attention(&facing_track, hazard, kUp, o);
  EXPECT_EQ(facing.attention, Attention::kFacing);
  ASSERT_TRUE(facing.angle_deg);
  EXPECT_LT(*facing.angle_deg, 20.0);  // only the hazard's height is off the horizontal face
  const Track away_track = track_with_pose(p, wrap_deg(yaw + 180), 5);
  const PersonAttention away = judge_attention(&away_track, hazard, kUp, o);
  EXPECT_EQ(away.attention, Attention::kAway);
  EXPECT_GT(*away.angle_deg, 150.0);
  // Just inside and just outside the limit.
  const Track edge_in = track_with_pose(p, yaw + 0.8 * o.facing_limit_deg, 5);
  const Track edge_out = track_with_pose(p, yaw + 1.5 * o.facing_limit_deg, 5);
  EXPECT_EQ(judge_attention(&edge_in, hazard, kUp, o).attention, Attention::kFacing);
  EXPECT_EQ(judge_attention(&edge_out, hazard, kUp, o).attention, Attention::kAway);
  // Doubt: a large sd or no pose is unknown (the angle is still reported with a pose).
  const Track unsure = track_with_pose(p, yaw, o.max_sigma_deg + 1);
  const PersonAttention u = judge_attention(&unsure, hazard, kUp, o);
  EXPECT_EQ(u.attention, Attention::kUnknown);
  EXPECT_TRUE(u.angle_deg);
  Track none = away_track;
  none.pose.reset();
  EXPECT_EQ(judge_attention(&none, hazard, kUp, o).attention, Attention::kUnknown);
  EXPECT_EQ(judge_attention(nullptr, hazard, kUp, o).attention, Attention::kUnknown);
  EXPECT_STREQ(to_string(Attention::kAway), "away");
}

// The rule's demand is never laxer than the zone's, never FAULT, and stricter by exactly the
// configured steps (capped at STOP) only for a person within the distance who does not face.
TEST(AttentionRule, OnlyEverStricterAndOnlyForANearPersonNotFacing) {
  const SafetyState states[] = {SafetyState::kClear, SafetyState::kWarning, SafetyState::kSlow,
                                SafetyState::kStop, SafetyState::kFault};
  const Attention attentions[] = {Attention::kFacing, Attention::kAway, Attention::kUnknown};
  for (double within : {0.0, 2.0})
    for (int steps = 1; steps <= 3; ++steps)
      for (SafetyState s : states)
        for (Attention a : attentions)
          for (double d : {0.5, 1.99, 2.0, 5.0, std::nan("")}) {
            AttentionOptions o;
            o.pose_model = "p.yml";
            o.stricter_within_m = within;
            o.stricter_steps = steps;
            const SafetyState r = attention_demand(s, d, a, o);
            EXPECT_GE(strictness(r), strictness(s));
            if (s != SafetyState::kFault) {
              EXPECT_NE(r, SafetyState::kFault);
            }
            const bool applies = within > 0 && a != Attention::kFacing && !(d >= within) &&
                                 strictness(s) < strictness(SafetyState::kStop);
            const int expected =
                applies ? std::min(strictness(s) + steps, strictness(SafetyState::kStop))
                        : strictness(s);
            EXPECT_EQ(strictness(r), expected)
                << "state " << s << " attention " << to_string(a) << " d " << d << " within "
                << within << " steps " << steps;
          }
}

TEST(AttentionOptions, ValidateNamesTheField) {
  AttentionOptions o;
  EXPECT_THROW(o.validate(), OptionError);  // no pose model
  o.pose_model = "p.yml";
  o.validate();
  o.stricter_steps = 0;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_CONTAINS(e.what(), "attention.stricter_steps = 0");
  }
}

// The cell: the floor 2 m below the camera, the hazard 1 m above it 3 m ahead; a slow zone of
// 2 m and a stop zone of 0.8 m. The person stands 1.5 m to the hazard's side (in the slow zone).
MonitorConfig attention_cell(double stricter_within_m) {
  MonitorConfig c;
  c.hazard_left = {0, 1.0, 3.0};
  c.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
  c.zones = {{"near", ZoneKind::kSlow, 2.0}, {"danger", ZoneKind::kStop, 0.8}};
  c.person_margin_m = 0;
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  testing_cell::allow_slow_frames(c.faults);
  AttentionOptions a;
  a.pose_model = "pose.yml.gz";
  a.stricter_within_m = stricter_within_m;
  c.attention = a;
  return c;
}

const cv::Vec3d kHead(1.5, 0.25, 3.0);  // 1.75 m tall, 1.5 m from the hazard on the floor

struct PersonRun {
  std::vector<MonitorStep> steps;
};

// Frames of the person with the pose (nullopt: the head has none) at confidence c.
// error_frames: frames on which the pose estimator "threw" (no pose, one error line).
PersonRun run_person(const MonitorConfig& c, std::optional<double> yaw_deg, double confidence,
                     int frames = 12, const std::set<int>& error_frames = {}) {
  Monitor monitor(c, make_rectified_rig({64, 48}, 60, {32, 24}, 0.1), std::nullopt);
  cv::RNG rng(9);
  PersonRun run;
  for (int i = 0; i < frames; ++i) {
    const StereoFrame f = testing_cell::noise_pair(rng, {64, 48}, std::to_string(i));
    PerceptionResult p;
    std::optional<PoseMeasurement> pose;
    if (yaw_deg) pose = PoseMeasurement{{*yaw_deg, 0, 0}, cv::Vec3d::all(confidence)};
    if (error_frames.count(i)) {
      pose.reset();
      p.pose_errors = {"head 0: the estimator threw"};
    }
    p.heads.emplace_back(kHead, cv::Rect(10, 10, 8, 8), 1.0, pose);
    run.steps.push_back(monitor.step(f, &p, "", steady_now_ns(), 1.0 + i * kDt));
  }
  return run;
}

TEST(AttentionMonitor, FacingAndFacingAwayComeOutRightAndTheRuleIsStricterOnlyForAway) {
  const MonitorConfig plain = attention_cell(0), rule = attention_cell(2.0);
  const double facing_yaw = yaw_facing(kHead, plain.hazard_left);
  const double away_yaw = wrap_deg(facing_yaw + 180);
  struct Case {
    const char* name;
    std::optional<double> yaw;
    double confidence;
    Attention expected;
  };
  const Case cases[] = {{"facing", facing_yaw, 0.9, Attention::kFacing},
                        {"away", away_yaw, 0.9, Attention::kAway},
                        {"no pose", std::nullopt, 0.9, Attention::kUnknown},
                        {"unsure", facing_yaw, 0.1, Attention::kUnknown}};
  for (const Case& k : cases) {
    const PersonRun without = run_person(plain, k.yaw, k.confidence);
    const PersonRun with = run_person(rule, k.yaw, k.confidence);
    for (std::size_t i = 1; i < with.steps.size(); ++i) {
      const MonitorStep& a = without.steps[i];
      const MonitorStep& b = with.steps[i];
      ASSERT_TRUE(a.faults.empty()) << a.faults.front();
      ASSERT_EQ(a.people.size(), 1u);
      ASSERT_TRUE(a.people[0].attention && a.attention);
      EXPECT_EQ(a.people[0].attention->attention, k.expected) << k.name << " frame " << i;
      // Without the rule the zones alone decide: SLOW (1.5 m, in the 2 m slow zone).
      EXPECT_EQ(a.state, SafetyState::kSlow) << k.name;
      // With it, one level stricter unless the person faces the hazard; never laxer.
      EXPECT_EQ(b.state, k.expected == Attention::kFacing ? SafetyState::kSlow : SafetyState::kStop)
          << k.name << " frame " << i;
      EXPECT_GE(strictness(b.state), strictness(a.state));
      EXPECT_EQ(a.attention->not_facing_in_slow_stop, k.expected == Attention::kFacing ? 0 : 1);
      if (k.expected != Attention::kFacing) {
        EXPECT_CONTAINS(b.zone_reason, "attention rule");
        EXPECT_CONTAINS(b.attention->rule_reason, std::string(to_string(k.expected)));
      }
    }
    // One change per track, on the first frame (from unknown), and none for one that stays
    // unknown.
    int changes = 0;
    for (const MonitorStep& s : without.steps)
      changes += static_cast<int>(s.attention->changes.size());
    EXPECT_EQ(changes, k.expected == Attention::kUnknown ? 0 : 1) << k.name;
  }
}

// A person beyond the rule's distance facing away: the rule leaves them alone, unless the person
// margin brings them within it.
TEST(AttentionMonitor, TheRuleLeavesFacingAndFarPeopleAlone) {
  const MonitorConfig far_rule = attention_cell(1.0);  // the person is 1.5 m away
  const double away_yaw = wrap_deg(yaw_facing(kHead, far_rule.hazard_left) + 180);
  const PersonRun r = run_person(far_rule, away_yaw, 0.9);
  for (std::size_t i = 1; i < r.steps.size(); ++i) {
    EXPECT_EQ(r.steps[i].people[0].attention->attention, Attention::kAway);
    EXPECT_EQ(r.steps[i].state, SafetyState::kSlow);
  }
  // The person margin counts, as for the zones: 1.5 m less 0.6 m is within 1.0 m.
  MonitorConfig margin = far_rule;
  margin.person_margin_m = 0.6;
  margin.zones = {{"near", ZoneKind::kSlow, 2.0}, {"danger", ZoneKind::kStop, 0.3}};
  const PersonRun m = run_person(margin, away_yaw, 0.9);
  for (std::size_t i = 1; i < m.steps.size(); ++i) EXPECT_EQ(m.steps[i].state, SafetyState::kStop);
}

// What the outputs carry: the status line's "attention" (only with attention on), the MQTT state
// payload, the event log's "attention" events (on a change only) and the Modbus register's count.
TEST(AttentionMonitor, StatusLineMqttPayloadAndEventsCarryIt) {
  const MonitorConfig c = attention_cell(2.0);
  const double away_yaw = wrap_deg(yaw_facing(kHead, c.hazard_left) + 180);
  const PersonRun r = run_person(c, away_yaw, 0.9, 6);
  const MonitorStep& s = r.steps.back();
  const std::string line = status_line(s);
  EXPECT_CONTAINS(line,
                  "\"attention\": {\"not_facing_in_slow_stop\": 1, \"facing\": 0, \"away\": 1");
  EXPECT_CONTAINS(line, "\"people\": [{\"track\": 1, \"attention\": \"away\", \"angle_deg\": ");
  EXPECT_CONTAINS(line, "\"pose_deg\": [");
  EXPECT_CONTAINS(line,
                  "\"rule\": \"track 1 at 1.50 m, within attention.stricter_within_m 2.00 m, away");
  const std::string mqtt = mqtt_state_json(s);
  EXPECT_CONTAINS(mqtt, "\"attention\": {\"not_facing_in_slow_stop\": 1");
  EXPECT_CONTAINS(mqtt, "\"attention\": \"away\"");
  // Off: the status line is exactly as before.
  MonitorConfig off = c;
  off.attention.reset();
  const PersonRun o = run_person(off, away_yaw, 0.9, 3);
  EXPECT_EQ(status_line(o.steps.back()).find("attention"), std::string::npos);
  EXPECT_FALSE(o.steps.back().people[0].attention);

  const std::filesystem::path events =
      test::process_temp_dir("headloc_attention_events") / "events.jsonl";
  {
    EventLog log(events);
    for (const MonitorStep& step : r.steps) log.log_step(step);
  }
  std::ifstream in(events);
  int attention_events = 0;
  for (std::string l; std::getline(in, l);)
    if (l.find("\"event\": \"attention\"") != std::string::npos) {
      ++attention_events;
      EXPECT_CONTAINS(l, "\"track\": 1, \"from\": \"unknown\", \"to\": \"away\", \"angle_deg\": ");
    }
  EXPECT_EQ(attention_events, 1);
  std::filesystem::remove(events);
}

// A pose estimator that throws on some frames: the step carries the error, the state machine
// goes on exactly as without it (the tracker's pose bridges the gap), and the event log reports
// the error once when it starts and once when it stops, not on every frame.
TEST(AttentionMonitor, PoseErrorsAreLoggedWhenTheyChangeAndChangeNoState) {
  const MonitorConfig c = attention_cell(2.0);
  const double away_yaw = wrap_deg(yaw_facing(kHead, c.hazard_left) + 180);
  const PersonRun clean = run_person(c, away_yaw, 0.9, 8);
  const PersonRun r = run_person(c, away_yaw, 0.9, 8, {3, 4, 5});
  ASSERT_EQ(r.steps.size(), clean.steps.size());
  for (std::size_t i = 0; i < r.steps.size(); ++i) {
    EXPECT_EQ(r.steps[i].pose_errors.size(), i >= 3 && i <= 5 ? 1U : 0U) << i;
    EXPECT_EQ(r.steps[i].state, clean.steps[i].state) << i;
  }
  const std::filesystem::path events =
      test::process_temp_dir("headloc_pose_error_events") / "events.jsonl";
  {
    EventLog log(events);
    for (const MonitorStep& step : r.steps) log.log_step(step);
  }
  std::ifstream in(events);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);)
    if (l.find("\"event\": \"pose_error\"") != std::string::npos) lines.push_back(l);
  ASSERT_EQ(lines.size(), 2U);
  EXPECT_CONTAINS(lines[0],
                  "\"frame\": \"3\", \"errors\": [\"head 0: the estimator threw\"], "
                  "\"active\": true");
  EXPECT_CONTAINS(lines[1], "\"frame\": \"6\", \"errors\": [], \"active\": false");
  std::filesystem::remove(events);
}

}  // namespace
}  // namespace headloc
