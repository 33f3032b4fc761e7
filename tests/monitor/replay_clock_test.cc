// The replay clock (replay_clock.h): the time-based faults of --replay-rate max from the replay's
// time and the declared budget alone.
#include "headloc/monitor/replay_clock.h"

#include <gtest/gtest.h>

#include <cmath>

#include "headloc/core/error.h"

namespace headloc {
namespace {

FaultOptions options(double deadline_ms, double watchdog_ms, double max_processing_ms) {
  FaultOptions f;
  f.frame_deadline_ms = deadline_ms;
  f.watchdog_ms = watchdog_ms;
  f.max_processing_ms = max_processing_ms;
  return f;
}

bool has(const std::vector<Fault>& faults, FaultCode code) {
  for (const Fault& f : faults)
    if (f.code == code) return true;
  return false;
}

TEST(ReplayClock, ABudgetWithinThePeriodJudgesEveryFrameAtItsTimePlusTheBudget) {
  ReplayClock clock(20, options(250, 500, 100));
  for (int i = 0; i < 5; ++i) {
    const double r = i / 30.0;
    const ReplayClock::FrameTimes t = clock.frame(r);
    EXPECT_TRUE(t.stale_steps_s.empty());
    EXPECT_DOUBLE_EQ(t.start_s, r);
    EXPECT_DOUBLE_EQ(t.judged_s, r + 0.020);
    EXPECT_FALSE(t.watchdog_trip_s);
    EXPECT_TRUE(clock.faults(t).empty());
  }
}

TEST(ReplayClock, ABudgetLongerThanThePeriodQueuesFramesAndTheirAgeGrows) {
  ReplayClock clock(50, options(120, 200, 100));
  double previous_age = -1;
  for (int i = 0; i < 6; ++i) {
    const double r = i * 0.030;
    const ReplayClock::FrameTimes t = clock.frame(r);
    const double age_ms = (t.judged_s - r) * 1000;
    EXPECT_NEAR(age_ms, 50 + 20 * i, 1e-6) << i;  // 20 ms more backlog per frame
    EXPECT_GT(age_ms, previous_age);
    previous_age = age_ms;
  }
}

TEST(ReplayClock, ABudgetOverMaxProcessingIsAnOverrunOnEveryFrame) {
  ReplayClock clock(40, options(250, 500, 30));
  for (int i = 0; i < 3; ++i) {
    const std::vector<Fault> f = clock.faults(clock.frame(i * 0.05));
    ASSERT_EQ(f.size(), 1u);
    EXPECT_EQ(f[0].code, FaultCode::kProcessingOverrun);
    EXPECT_NE(f[0].detail.find("replay"), std::string::npos) << f[0].detail;
  }
}

TEST(ReplayClock, AGapInTheRecordingGivesStaleStepsEveryDeadlineAfterTheLastStep) {
  ReplayClock clock(10, options(100, 300, 50));
  clock.frame(0.0);  // judged at 0.010
  const ReplayClock::FrameTimes t = clock.frame(0.375);
  ASSERT_EQ(t.stale_steps_s.size(), 3u);  // at 0.110, 0.210, 0.310; the frame comes at 0.375
  EXPECT_NEAR(t.stale_steps_s[0], 0.110, 1e-9);
  EXPECT_NEAR(t.stale_steps_s[2], 0.310, 1e-9);
  EXPECT_NEAR(t.silent_ms, 75, 1e-6);  // since the last stale step
  EXPECT_FALSE(t.watchdog_trip_s);
  // A frame just within the deadline makes none.
  EXPECT_TRUE(clock.frame(0.475).stale_steps_s.empty());
}

TEST(ReplayClock, AVeryLongGapKeepsTheFirstStepsAndTheLast) {
  ReplayClock clock(10, options(100, 300, 50));
  clock.frame(0.0);
  const double r = 3600.0;  // an hour
  const ReplayClock::FrameTimes t = clock.frame(r);
  ASSERT_EQ(t.stale_steps_s.size(), ReplayClock::kMaxStaleSteps);
  EXPECT_LT(t.stale_steps_s.back(), r);
  EXPECT_GT(t.stale_steps_s.back(), r - 0.1 - 1e-9);
  for (std::size_t i = 1; i < t.stale_steps_s.size(); ++i)
    EXPECT_GT(t.stale_steps_s[i], t.stale_steps_s[i - 1]);
}

TEST(ReplayClock, ABudgetLongerThanTheWatchdogTripsIt) {
  ReplayClock clock(150, options(100, 120, 200));
  const ReplayClock::FrameTimes first = clock.frame(0.0);
  ASSERT_TRUE(first.watchdog_trip_s);
  EXPECT_NEAR(*first.watchdog_trip_s, 0.120, 1e-9);
  const std::vector<Fault> f = clock.faults(first);
  EXPECT_TRUE(has(f, FaultCode::kWatchdog));
  EXPECT_FALSE(has(f, FaultCode::kProcessingOverrun));  // 150 <= max_processing_ms 200
  EXPECT_EQ(clock.watchdog_fault(first).detail,
            "pipeline silent for 150 ms on the replay clock (watchdog_ms 120)");
}

TEST(ReplayClock, TheBudgetIsChecked) {
  EXPECT_THROW(ReplayClock(0, FaultOptions{}), OptionError);
  EXPECT_THROW(ReplayClock(-5, FaultOptions{}), OptionError);
  EXPECT_THROW(ReplayClock(60001, FaultOptions{}), OptionError);
  try {
    ReplayClock(std::nan(""), FaultOptions{});
    ADD_FAILURE() << "no error";
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("--replay-budget-ms"), std::string::npos) << e.what();
  }
}

TEST(ReplayFramePeriod, IsTheMedianRecordedGapOrTheNominalRate) {
  using T = std::vector<std::optional<std::int64_t>>;
  EXPECT_DOUBLE_EQ(replay_frame_period_s(T{}, 30), 1.0 / 30);
  EXPECT_DOUBLE_EQ(replay_frame_period_s(T{std::nullopt, 5}, 25), 1.0 / 25);
  // Gaps 40, 40, 500 (a pause) and 40 ms: the median is 40 ms.
  EXPECT_NEAR(replay_frame_period_s(T{0, 40000000, 80000000, 580000000, 620000000}, 30), 0.040,
              1e-12);
}

}  // namespace
}  // namespace headloc
