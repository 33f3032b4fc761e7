#include "headloc/testing/sequence_eval.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/error.h"
#include "headloc/io/replay.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using S = SafetyState;

const std::vector<Zone> kZones = {{"approach", ZoneKind::kWarning, 3.0},
                                  {"near", ZoneKind::kSlow, 2.0},
                                  {"danger", ZoneKind::kStop, 1.0}};

// A replay of `frames` tiny grey pairs at 30 fps with the given truth.csv text.
fs::path make_replay(const std::string& name, int frames, const std::string& truth_csv) {
  const fs::path dir =
      fs::temp_directory_path() / ("headloc_seq_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  ReplayRecorder rec(dir, ".png");
  for (int i = 0; i < frames; ++i) {
    StereoFrame f;
    f.left = cv::Mat(4, 4, CV_8UC3, cv::Scalar(90, 90, 90));
    f.right = f.left.clone();
    f.t_left_ns = 1000000000LL + i * 33333333LL;
    f.t_right_ns = f.t_left_ns;
    rec.write(f);
  }
  std::ofstream(dir / "truth.csv") << truth_csv;
  return dir;
}

std::vector<TruthFrame> truth(std::initializer_list<std::optional<double>> d) {
  std::vector<TruthFrame> t;
  long i = 0;
  for (const auto& v : d) {
    TruthFrame f;
    f.number = i;
    f.t_s = static_cast<double>(i++) / 30.0;
    f.nearest_m = v;
    t.push_back(f);
  }
  return t;
}

std::map<long, S> states(std::initializer_list<S> list) {
  std::map<long, S> m;
  long i = 0;
  for (S s : list) m[i++] = s;
  return m;
}

TEST(SequenceEval, DemandedStateIsTheStrictestDiscHoldingThePerson) {
  EXPECT_EQ(demanded_state(std::nullopt, kZones), S::kClear);
  EXPECT_EQ(demanded_state(3.5, kZones), S::kClear);
  EXPECT_EQ(demanded_state(3.0, kZones), S::kWarning);
  EXPECT_EQ(demanded_state(1.5, kZones), S::kSlow);
  EXPECT_EQ(demanded_state(0.2, kZones), S::kStop);
  Zone box{"box", ZoneKind::kStop, 0, FloorBox{}};
  EXPECT_THROW(demanded_state(1.0, {box}), Error);
}

TEST(SequenceEval, OneFrameOfLagIsAllowedTwoAreNot) {
  const auto t = truth({4.0, 0.5, 0.5, 0.5});  // CLEAR, then STOP from frame 1
  // STOP one frame late: allowed.
  SequenceScore ok = score_sequence(t, states({S::kClear, S::kClear, S::kStop, S::kStop}), kZones);
  EXPECT_EQ(ok.less_strict, 0);
  ASSERT_EQ(ok.time_to_state_s[S::kStop].size(), 1u);
  EXPECT_NEAR(ok.time_to_state_s[S::kStop][0], 1.0 / 30.0, 1e-9);
  // Two frames late: frame 2 is less strict than the truth demands.
  SequenceScore late =
      score_sequence(t, states({S::kClear, S::kClear, S::kSlow, S::kStop}), kZones);
  EXPECT_EQ(late.less_strict, 1);
  EXPECT_EQ(late.less_strict_frames, std::vector<long>{2});
  EXPECT_EQ(late.person_frames[S::kStop], 3);
  EXPECT_EQ(late.person_frames_missed[S::kStop], 2);
  // Without lag, the first late frame counts too.
  EXPECT_EQ(
      score_sequence(t, states({S::kClear, S::kClear, S::kStop, S::kStop}), kZones, 0).less_strict,
      1);
}

TEST(SequenceEval, FaultFramesMustBeFaultAndNeverReachedIsCounted) {
  auto t = truth({4.0, 4.0, 4.0, 4.0});
  t[1].fault = t[2].fault = true;
  const SequenceScore s =
      score_sequence(t, states({S::kClear, S::kFault, S::kStop, S::kClear}), kZones);
  EXPECT_EQ(s.fault_frames, 2);
  EXPECT_EQ(s.fault_frames_missed, 1);  // frame 2 was STOP, not FAULT
  EXPECT_EQ(s.less_strict, 1);          // and so less strict than FAULT (frame 1 demanded it too)
  EXPECT_EQ(s.never_reached.count(S::kFault), 0u);
  EXPECT_EQ(s.false_stops, 0);  // FAULT/STOP were demanded
}

TEST(SequenceEval, FalseStopsAndSlowsAreEntriesNotFrames) {
  const auto t = truth({5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0});
  const SequenceScore s = score_sequence(t,
                                         states({S::kFault, S::kClear, S::kStop, S::kStop, S::kSlow,
                                                 S::kClear, S::kWarning, S::kSlow, S::kClear}),
                                         kZones);
  EXPECT_EQ(s.false_stops, 1) << "the start-up FAULT is not counted; the STOP at 2-3 is one entry";
  // The step down from that STOP through SLOW (the hold) is part of the same event; the entry
  // from WARNING into SLOW at 7 is a false slow.
  EXPECT_EQ(s.false_slows, 1);
  EXPECT_NEAR(s.duration_s, 9.0 / 30.0, 1e-9);
}

TEST(SequenceEval, TheStartUpFaultDoesNotHideAStopThatFollowsIt) {
  // Nobody in the cell: the monitor starts in FAULT (by design) and goes straight to STOP, where
  // it stays. That is one false stop and every STOP frame stood for nothing.
  const auto t = truth({5.0, 5.0, 5.0, 5.0, 5.0, 5.0});
  const SequenceScore s = score_sequence(
      t, states({S::kFault, S::kFault, S::kStop, S::kStop, S::kStop, S::kStop}), kZones);
  EXPECT_EQ(s.false_stops, 1);
  EXPECT_EQ(s.unneeded_stop_frames, 4) << "the start-up FAULT frames are not counted";
  // Or to SLOW: a false slow, and every SLOW frame slowed for nothing.
  const SequenceScore slow = score_sequence(
      t, states({S::kFault, S::kSlow, S::kSlow, S::kSlow, S::kWarning, S::kWarning}), kZones);
  EXPECT_EQ(slow.false_slows, 1);
  EXPECT_EQ(slow.unneeded_slow_frames, 3);
  EXPECT_EQ(slow.false_stops, 0);
  // Start-up FAULT, then CLEAR: nothing counted.
  const SequenceScore ok = score_sequence(
      t, states({S::kFault, S::kFault, S::kClear, S::kClear, S::kClear, S::kClear}), kZones);
  EXPECT_EQ(ok.false_stops, 0);
  EXPECT_EQ(ok.unneeded_stop_frames, 0);
}

TEST(SequenceEval, AStopHeldAfterTheDemandCountsOnlyBeyondTheHoldWindow) {
  // A person in the stop zone on frames 0-1, then gone: the monitor holds STOP for 50 frames.
  std::vector<std::optional<double>> d(60, 5.0);
  d[0] = d[1] = 0.5;
  std::vector<TruthFrame> t;
  std::map<long, S> shown;
  for (long i = 0; i < 60; ++i) {
    TruthFrame f;
    f.number = i;
    f.t_s = static_cast<double>(i) / 30.0;
    f.nearest_m = d[static_cast<std::size_t>(i)];
    t.push_back(f);
    shown[i] = i < 52 ? S::kStop : S::kClear;
  }
  const SequenceScore s = score_sequence(t, shown, kZones);
  EXPECT_EQ(s.false_stops, 0);
  // Frames 2..31 are within 1 s of the last demand (frame 1); 32..51 are not.
  EXPECT_EQ(s.unneeded_stop_frames, 20);
  // A FAULT the truth demanded, then a STOP held after it: the FAULT was demanded (not a start-up
  // FAULT) and the STOP is its hold.
  auto tf = truth({5.0, 5.0, 5.0});
  tf[0].fault = true;
  const SequenceScore f = score_sequence(tf, states({S::kFault, S::kStop, S::kClear}), kZones);
  EXPECT_EQ(f.false_stops, 0);
  EXPECT_EQ(f.unneeded_stop_frames, 0);
}

TEST(SequenceEval, AMissingStatusLineCountsAsClear) {
  const auto t = truth({0.5, 0.5});
  const SequenceScore s = score_sequence(t, states({S::kStop}), kZones);
  EXPECT_EQ(s.unanswered, 1);
  EXPECT_EQ(s.less_strict, 1);
}

TEST(SequenceEval, ScoresAddUp) {
  const auto t = truth({0.5, 0.5});
  SequenceScore a = score_sequence(t, states({S::kStop, S::kClear}), kZones);
  const SequenceScore b = score_sequence(t, states({S::kClear, S::kClear}), kZones);
  a += b;
  EXPECT_EQ(a.frames, 4);
  EXPECT_EQ(a.less_strict, 3);
  EXPECT_EQ(a.person_frames[S::kStop], 4);
}

TEST(SequenceEval, ReadsTheReplaysTruthWithPeopleAndFaults) {
  const fs::path dir = make_replay("read", 4,
                                   "frame,distance_m,x,fault\n"
                                   "0000,2.5,0.1,0\n"
                                   "1,1.5,0.1,0\n"
                                   "0001,0.8,0.2,0\n"  // a second person on frame 1
                                   "0002,,,1\n");
  const std::vector<TruthFrame> t = read_sequence_truth(dir);
  ASSERT_EQ(t.size(), 4u);
  EXPECT_EQ(t[0].nearest_m, 2.5);
  EXPECT_EQ(t[1].nearest_m, 0.8);
  EXPECT_FALSE(t[2].nearest_m.has_value());
  EXPECT_TRUE(t[2].fault);
  EXPECT_FALSE(t[3].nearest_m.has_value());
  EXPECT_NEAR(t[3].t_s, 0.1, 1e-6);
  fs::remove_all(dir);
}

TEST(SequenceEval, MalformedTruthIsAnErrorNamingTheLine) {
  const auto expect_error = [](const std::string& csv, const std::string& part) {
    const fs::path dir = make_replay("bad", 2, csv);
    try {
      read_sequence_truth(dir);
      ADD_FAILURE() << "no error for " << csv;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
    fs::remove_all(dir);
  };
  expect_error("", "empty");
  expect_error("frame,x\n0,1\n", "lacks the columns");
  expect_error("frame,distance_m\n0,abc\n", "line 2");
  expect_error("frame,distance_m\n0,-1\n", "not a distance");
  expect_error("frame,distance_m\nx7,1\n", "not a frame number");
  expect_error("frame,distance_m\n0,1,2\n", "3 columns, expected 2");
  expect_error("frame,distance_m\n9,1\n", "frame 9 is not in the replay");
  expect_error("frame,distance_m,fault\n0,1,2\n", "not 0 or 1");
}

TEST(SequenceEval, StatusLogTakesTheLeastStrictLinePerFrame) {
  const fs::path p =
      fs::temp_directory_path() / ("headloc_seq_status_" + std::to_string(::getpid()));
  std::ofstream(p)
      << "{\"frame\": \"0000\", \"state\": \"STOP\", \"nearest_m\": 0.5, \"faults\": []}\n"
         "{\"frame\": \"0001\", \"state\": \"FAULT\", \"nearest_m\": null, \"faults\": "
         "[\"watchdog\"]}\n"
         "{\"frame\": \"0001\", \"state\": \"SLOW\", \"nearest_m\": 1.5, \"faults\": []}\n"
         "{\"frame\": \"\", \"state\": \"FAULT\", \"nearest_m\": null, \"faults\": "
         "[\"run_error\"]}\n";
  const auto m = read_status_states(p);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_EQ(m.at(0), S::kStop);
  EXPECT_EQ(m.at(1), S::kSlow);
  for (const std::string bad :
       {"not json", "{\"frame\": \"0\"}", "{\"frame\": 3, \"state\": \"STOP\"}",
        "{\"frame\": \"0\", \"state\": \"HALT\"}", "{\"frame\": \"a1\", \"state\": \"STOP\"}"}) {
    std::ofstream(p) << bad << "\n";
    EXPECT_THROW(read_status_states(p), FileError) << bad;
  }
  fs::remove(p);
}

TEST(SequenceEval, PoissonUpperBoundIsTheExactOneSidedBound) {
  constexpr double kTol = 1e-3;
  EXPECT_NEAR(poisson_upper_bound(0), 2.9957, kTol);  // -ln 0.05
  EXPECT_NEAR(poisson_upper_bound(1), 4.7439, kTol);  // chi2(0.95, 4) / 2
  EXPECT_NEAR(poisson_upper_bound(3), 7.7537, kTol);
  EXPECT_NEAR(poisson_upper_bound(0, 0.99), 4.6052, kTol);
  EXPECT_THROW(poisson_upper_bound(-1), OptionError);
  EXPECT_THROW(poisson_upper_bound(0, 1.0), OptionError);
}

}  // namespace
}  // namespace headloc
