// The ISO/TS 15066 protective separation distance (headloc/monitor/separation.h): the worked
// example of docs/safety.md, the robot speed from a PLC's registers going stale, the demands.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <sstream>

#include "headloc/core/error.h"
#include "headloc/monitor/separation.h"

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

}  // namespace
}  // namespace headloc
