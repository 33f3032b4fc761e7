#include "headloc/monitor/state_machine.h"

#include <gtest/gtest.h>

#include <random>

#include "headloc/monitor/zones.h"

namespace headloc {
namespace {

constexpr double kDt = 1.0 / 30.0;  // frame period, seconds
const std::vector<Fault> kNoFaults;

std::vector<Zone> cell_zones() {
  return {{"approach", ZoneKind::kWarning, 2.6},
          {"near", ZoneKind::kSlow, 1.8},
          {"danger", ZoneKind::kStop, 1.0}};
}

TEST(Zones, ClassifyByTheSmallestZoneContainingTheDistance) {
  const auto zones = cell_zones();
  EXPECT_EQ(classify_distance(zones, 3.0).state, SafetyState::kClear);
  EXPECT_EQ(classify_distance(zones, 3.0).zone, nullptr);
  EXPECT_EQ(classify_distance(zones, 2.6).state, SafetyState::kWarning);  // the limit is inside
  EXPECT_EQ(classify_distance(zones, 2.0).state, SafetyState::kWarning);
  EXPECT_EQ(classify_distance(zones, 1.5).state, SafetyState::kSlow);
  EXPECT_EQ(classify_distance(zones, 0.2).state, SafetyState::kStop);
  EXPECT_EQ(classify_distance(zones, 0.2).zone->name, "danger");
}

TEST(Zones, FloorDistanceIgnoresHeightAboveTheFloor) {
  constexpr double kTol = 1e-12;
  const cv::Vec4d floor(0, -1, 0, 2.0);  // camera frame y down, floor 2 m below the camera
  const cv::Vec3d hazard(0, 1.0, 3.0);   // 1 m above the floor
  const cv::Vec3d head(0.3, 0.2, 3.4);   // 1.8 m above the floor
  EXPECT_NEAR(floor_distance(hazard, head, floor), 0.5, kTol);
  EXPECT_NEAR(height_above_floor(head, floor), 1.8, kTol);
  // A tilted floor: rotate everything and the distance stays.
  const double a = 0.4;
  const cv::Matx33d R(1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a));
  const cv::Vec3d n = R * cv::Vec3d(0, -1, 0);
  const cv::Vec4d tilted(n[0], n[1], n[2], 2.0);
  EXPECT_NEAR(floor_distance(R * hazard, R * head, tilted), 0.5, kTol);
}

TEST(SafetyStateMachine, StartsInFaultAndNeedsAResetWithTheInterlock) {
  SafetyStateMachine m({.hold_time_s = 0.5, .restart_interlock = true});
  EXPECT_EQ(m.state(), SafetyState::kFault);
  double t = 0;
  for (int i = 0; i < 30; ++i, t += kDt) m.update(t, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kStop);  // faults cleared, waiting for the reset
  EXPECT_TRUE(m.awaiting_reset());
  m.request_reset();
  const auto tr = m.update(t, SafetyState::kClear, kNoFaults, "");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->from, SafetyState::kStop);
  EXPECT_EQ(tr->to, SafetyState::kClear);
  EXPECT_EQ(m.last_reset_accepted(), std::optional<bool>(true));
}

TEST(SafetyStateMachine, StricterAtOnceLessStrictAfterTheHoldTime) {
  SafetyStateMachine m({.hold_time_s = 1.0, .restart_interlock = false}, SafetyState::kClear);
  auto tr = m.update(0.0, SafetyState::kSlow, kNoFaults, "track 1 at 1.5 m in 'near'");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->to, SafetyState::kSlow);
  EXPECT_EQ(tr->reason, "track 1 at 1.5 m in 'near'");
  EXPECT_FALSE(m.update(0.5, SafetyState::kWarning, kNoFaults, ""));  // held
  EXPECT_EQ(m.state(), SafetyState::kSlow);
  EXPECT_FALSE(m.update(0.99, SafetyState::kClear, kNoFaults, ""));
  tr = m.update(1.0, SafetyState::kClear, kNoFaults, "");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->to, SafetyState::kWarning);  // WARNING was still seen at 0.5 s
  EXPECT_FALSE(m.update(1.49, SafetyState::kClear, kNoFaults, ""));
  tr = m.update(1.5, SafetyState::kClear, kNoFaults, "");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->to, SafetyState::kClear);
}

TEST(SafetyStateMachine, StopNeedsAResetThatIsRefusedWhileSomeoneIsInside) {
  SafetyStateMachine m({.hold_time_s = 0.5, .restart_interlock = true}, SafetyState::kClear);
  m.update(0.0, SafetyState::kStop, kNoFaults, "in danger");
  m.request_reset();
  m.update(0.1, SafetyState::kStop, kNoFaults, "in danger");
  EXPECT_EQ(m.last_reset_accepted(), std::optional<bool>(false));
  EXPECT_EQ(m.state(), SafetyState::kStop);
  m.update(2.0, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kStop);  // a refused reset is not remembered
  EXPECT_TRUE(m.awaiting_reset());
  m.request_reset();
  m.update(2.1, SafetyState::kWarning, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kWarning);  // never below the demand
}

TEST(SafetyStateMachine, FaultCommandsAsStopAndSaysWhy) {
  SafetyStateMachine m({.hold_time_s = 0.2, .restart_interlock = false}, SafetyState::kClear);
  const std::vector<Fault> black = {{FaultCode::kLeftBlack, "left image black: mean grey 0 < 12"}};
  const auto tr = m.update(0.0, SafetyState::kClear, black, "");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->to, SafetyState::kFault);
  EXPECT_TRUE(commands_stop(m.state()));
  EXPECT_NE(tr->reason.find("left_black"), std::string::npos) << tr->reason;
  m.update(0.1, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kFault);  // hold time
  m.update(0.3, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kClear);  // no interlock
}

// The start state FAULT counts as seen at the first update: it is left only after hold_time_s of
// fault-free frames (it used to be left at the very first frame, whatever the hold time).
TEST(SafetyStateMachine, TheInitialFaultIsLeftOnlyAfterTheHoldTime) {
  SafetyStateMachine m({.hold_time_s = 0.5, .restart_interlock = false});
  const double t0 = 10.0;  // the monitor's clock need not start at 0
  for (double t = t0; t < t0 + 0.5 - 1e-9; t += kDt) {
    m.update(t, SafetyState::kClear, kNoFaults, "");
    EXPECT_EQ(m.state(), SafetyState::kFault) << "at " << t - t0 << " s";
  }
  const auto tr = m.update(t0 + 0.5, SafetyState::kClear, kNoFaults, "");
  ASSERT_TRUE(tr);
  EXPECT_EQ(tr->to, SafetyState::kClear);
}

// With the interlock, start-up needs a reset too, and only once the hold time has passed: a reset
// during the start-up FAULT is refused (and not remembered).
TEST(SafetyStateMachine, WithTheInterlockTheStartUpResetIsAcceptedOnlyAfterTheHoldTime) {
  SafetyStateMachine m({.hold_time_s = 0.5, .restart_interlock = true});
  m.request_reset();
  m.update(0.0, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kFault);
  EXPECT_EQ(m.last_reset_accepted(), std::optional<bool>(false));
  EXPECT_FALSE(m.awaiting_reset());
  m.update(0.49, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kFault);
  m.update(0.5, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kStop);
  EXPECT_TRUE(m.awaiting_reset());
  m.request_reset();
  m.update(0.55, SafetyState::kClear, kNoFaults, "");
  EXPECT_EQ(m.state(), SafetyState::kClear);
  EXPECT_EQ(m.last_reset_accepted(), std::optional<bool>(true));
}

// "Waiting for reset" (Modbus register 5) is true only while a reset is all that is missing: not
// while a stop demand or a fault is present, nor during the hold time.
TEST(SafetyStateMachine, AwaitingResetOnlyWhileTheResetIsAllThatIsMissing) {
  SafetyStateMachine m({.hold_time_s = 0.5, .restart_interlock = true}, SafetyState::kClear);
  m.update(0.0, SafetyState::kStop, kNoFaults, "in danger");
  EXPECT_FALSE(m.awaiting_reset());
  m.update(0.6, SafetyState::kClear, kNoFaults, "");
  EXPECT_TRUE(m.awaiting_reset());
  m.update(0.7, SafetyState::kStop, kNoFaults, "in danger again");  // same level: no transition
  EXPECT_EQ(m.state(), SafetyState::kStop);
  EXPECT_FALSE(m.awaiting_reset()) << "a stop demand is present: a reset would be refused";
  m.update(0.8, SafetyState::kClear, kNoFaults, "");
  EXPECT_FALSE(m.awaiting_reset()) << "the hold time has not passed since the stop demand";
  m.update(1.2, SafetyState::kClear, kNoFaults, "");
  EXPECT_TRUE(m.awaiting_reset());
}

// Property test: over random distance and fault sequences, the state is never less strict than
// the demand, a stricter demand is entered in the same update, and the state only steps down
// after the hold time.
TEST(SafetyStateMachine, PropertiesOverRandomSequences) {
  const auto zones = cell_zones();
  std::mt19937 rng(20261213);
  std::uniform_real_distribution<double> step(-0.4, 0.4);
  std::bernoulli_distribution fault(0.01), reset(0.05), interlock(0.5);
  for (int run = 0; run < 200; ++run) {
    const StateMachineOptions opts{.hold_time_s = 0.3 * (run % 4),
                                   .restart_interlock = interlock(rng)};
    SafetyStateMachine m(opts, SafetyState::kClear);
    double d = 3.0, t = 0;
    SafetyState prev = m.state();
    double last_stricter_or_equal_demand[5] = {0, 0, 0, 0, 0};
    for (int i = 0; i < 300; ++i, t += kDt) {
      d = std::clamp(d + step(rng), 0.0, 4.0);
      std::vector<Fault> faults;
      if (fault(rng)) faults.push_back({FaultCode::kFrameStale, "test"});
      if (reset(rng)) m.request_reset();
      const SafetyState zone = classify_distance(zones, d).state;
      const SafetyState demand = faults.empty() ? zone : SafetyState::kFault;
      for (int l = 0; l <= strictness(demand); ++l) last_stricter_or_equal_demand[l] = t;
      m.update(t, zone, faults, "");
      const SafetyState s = m.state();
      ASSERT_GE(strictness(s), strictness(demand)) << "run " << run << " frame " << i;
      if (strictness(demand) > strictness(prev)) {
        ASSERT_EQ(s, demand);
      }
      if (strictness(s) < strictness(prev)) {
        // Stepping down: nothing at the previous level within the hold time.
        ASSERT_GE(t - last_stricter_or_equal_demand[strictness(prev)], opts.hold_time_s - 1e-9)
            << "run " << run << " frame " << i;
        if (opts.restart_interlock && commands_stop(prev) && !commands_stop(s)) {
          ASSERT_EQ(m.last_reset_accepted(), std::optional<bool>(true));
        }
      }
      prev = s;
    }
  }
}

}  // namespace
}  // namespace headloc
