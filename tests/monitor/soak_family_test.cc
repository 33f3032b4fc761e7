// monitor-soak --family end to end, through the built programs: the cell's background learned by
// headloc-monitor from the family's empty render, then a few seconds of the family rendered in
// memory through the real pipeline (run_monitor_app), scored and reported (stdout, JSON, the
// status log of every frame); bad input refused naming it; --help lists the exit statuses.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "../common/command.h"
#include "headloc/testing/sequence_eval.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/";
const std::string kSrc = HEADLOC_SOURCE_DIR;

// The family's cell at an image size: its empty render, config and learned background.
struct Cell {
  fs::path dir;
  std::string setup_output;
  explicit Cell(const std::string& size) {
    dir = fs::temp_directory_path() /
          ("headloc_soak_family_" + size + "_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    const test::CommandResult made = test::run_shell(
        kBin + "monitor-make-sequence --family flicker --seed 1 --seconds 1 --empty --size " +
        size + " --ellipsoid-heads --out " + (dir / "empty").string());
    setup_output = made.output;
    std::smatch m;
    if (made.status != 0 ||
        !std::regex_search(made.output, m, std::regex(R"(hazard: (\[[^\]]+\]))")))
      return;
    std::ofstream(dir / "cell.yml")
        << "rig: empty/rig.yml\nskin_model: " << kSrc << "/models/skin_default.yml\n"
        << "background: background.yml\nhazard: " << m[1] << "\nzones:\n"
        << "  - {name: approach, kind: warning, distance_m: 3.0}\n"
        << "  - {name: near, kind: slow, distance_m: 2.2}\n"
        << "  - {name: danger, kind: stop, distance_m: 1.6}\n"
        << "hold_time_s: 0.3\nrestart_interlock: false\npresence: {learn_frames: 10}\n"
        << "coverage: {warn_only: true}\n";
    const test::CommandResult learned =
        test::run_shell(kBin + "headloc-monitor --config " + (dir / "cell.yml").string() +
                        " --replay " + (dir / "empty").string() + " --learn-background");
    setup_output += learned.output;
  }
  ~Cell() { fs::remove_all(dir); }
  std::string config() const { return (dir / "cell.yml").string(); }
  bool ready() const { return fs::exists(dir / "background.yml"); }
};
const Cell& cell() {  // the monitor's size
  static const Cell c("640x480");
  return c;
}
const Cell& small_cell() {
  static const Cell c("320x240");
  return c;
}

std::string soak(const std::string& args, const Cell& c = cell()) {
  return kBin + "monitor-soak --config " + c.config() + " --out " + (c.dir / "soak").string() +
         " " + args;
}

TEST(SoakFamily, RunsTheRealPipelineOnTheFamilyAndReportsPerHour) {
  ASSERT_TRUE(cell().ready()) << cell().setup_output;
  const fs::path json = cell().dir / "soak.json";
  const test::CommandResult r = test::run_shell(
      soak("--family flicker --seed 1 --seconds 2 --cycle-seconds 1 --json " + json.string()));
  ASSERT_EQ(r.status, 0) << r.output;
  // The pipeline of headloc-monitor: its start-up lines and run summary.
  EXPECT_NE(r.output.find("pipeline: rectify + SAD disparity"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("source: family flicker seed 1 in memory (60 frames, a cycle of 30"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("frame 60/60"), std::string::npos) << r.output;  // progress
  EXPECT_NE(r.output.find("family flicker seed 1: 60 frames = 0.0006 h"), std::string::npos)
      << r.output;
  EXPECT_TRUE(
      std::regex_search(r.output, std::regex(R"(false stops \d+ \([0-9.]+/h, < [0-9.]+/h)")))
      << r.output;
  // A status line for every frame, numbered as the truth.
  const std::map<long, SafetyState> states = read_status_states(cell().dir / "soak/status.jsonl");
  ASSERT_EQ(states.size(), 60u);
  EXPECT_EQ(states.begin()->first, 0);
  EXPECT_EQ(states.rbegin()->first, 59);
  EXPECT_EQ(states.at(0), SafetyState::kFault);  // the start-up FAULT
  // The person stands 2.6 m out, in the warning zone: after start-up, never CLEAR, never STOP
  // (the scorer's figures below say how often it slowed).
  for (long f = 20; f < 60; ++f) {
    EXPECT_NE(states.at(f), SafetyState::kClear) << f;
    EXPECT_NE(states.at(f), SafetyState::kStop) << f;
  }
  const nlohmann::json j = nlohmann::json::parse(test::read_text(json.string()));
  EXPECT_EQ(j["family"], "flicker");
  EXPECT_EQ(j["frames"], 60);
  EXPECT_EQ(j["cycle_frames"], 30);
  EXPECT_EQ(j["unanswered_frames"], 0);
  EXPECT_EQ(j["less_strict_frames"], 0);
  EXPECT_EQ(j["ended_early"], false);
  const double hours = 60 / 30.0 / 3600;
  EXPECT_NEAR(j["false_stops_per_hour_upper95"].get<double>(),
              poisson_upper_bound(j["false_stops"].get<int>()) / hours, 0.01);
  EXPECT_NEAR(j["false_slows_per_hour"].get<double>(), j["false_slows"].get<int>() / hours, 0.01);
}

// The first loop is the rendered sequence: its status lines are headloc-monitor's on the replay
// folder monitor-make-sequence writes, field for field (only the frame's name differs: "0" for
// "0000").
TEST(SoakFamily, TheFirstLoopGivesTheStatusLinesOfTheRenderedReplay) {
  ASSERT_TRUE(cell().ready()) << cell().setup_output;
  const fs::path seq = cell().dir / "flicker_replay", replay_log = cell().dir / "replay.jsonl";
  test::CommandResult r =
      test::run_shell(kBin + "monitor-make-sequence --family flicker --seed 1 --seconds 1 --out " +
                      seq.string() + " && " + kBin + "headloc-monitor --config " + cell().config() +
                      " --replay " + seq.string() + " --status-log " + replay_log.string());
  ASSERT_EQ(r.status, 0) << r.output;
  r = test::run_shell(soak("--family flicker --seed 1 --seconds 1 --cycle-seconds 1"));
  ASSERT_EQ(r.status, 0) << r.output;
  std::ifstream a(replay_log), b(cell().dir / "soak/status.jsonl");
  std::string la, lb;
  int lines = 0;
  while (std::getline(a, la)) {
    ASSERT_TRUE(std::getline(b, lb)) << "the soak's log is shorter, line " << lines;
    nlohmann::json ja = nlohmann::json::parse(la), jb = nlohmann::json::parse(lb);
    EXPECT_EQ(std::stol(ja["frame"].get<std::string>()), std::stol(jb["frame"].get<std::string>()));
    ja.erase("frame");
    jb.erase("frame");
    EXPECT_EQ(ja, jb) << "line " << lines;
    ++lines;
  }
  EXPECT_FALSE(std::getline(b, lb)) << "the soak's log is longer";
  EXPECT_EQ(lines, 30);
}

TEST(SoakFamily, AWallLimitEndsTheRunAndScoresWhatWasPlayed) {
  ASSERT_TRUE(cell().ready()) << cell().setup_output;
  const test::CommandResult r =
      test::run_shell(soak("--family flicker --seconds 600 --cycle-seconds 1 --max-wall-s 1"));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("(ended early: --max-wall-s or a signal)"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("frames without a status line 0"), std::string::npos) << r.output;
}

// At 320x240 the monitor does not see the person standing 4.7 m from the cameras (the pipeline's
// pixel thresholds are for 640x480): frames less strict than the truth, exit status 3.
TEST(SoakFamily, FramesLessStrictThanTheTruthExitWithThree) {
  ASSERT_TRUE(small_cell().ready()) << small_cell().setup_output;
  const test::CommandResult r = test::run_shell(
      soak("--family flicker --seconds 2 --cycle-seconds 1 --size 320x240", small_cell()));
  EXPECT_EQ(r.status, 3) << r.output;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r.output, m, std::regex(R"(laxer frames (\d+))"))) << r.output;
  EXPECT_GT(std::stoi(m[1]), 0) << r.output;
}

TEST(SoakFamily, BadInputIsRefusedNamingIt) {
  ASSERT_TRUE(small_cell().ready()) << small_cell().setup_output;
  test::CommandResult r = test::run_shell(soak("--family juggling --size 320x240", small_cell()));
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("family 'juggling' is not one of"), std::string::npos) << r.output;
  r = test::run_shell(soak("--family flicker", small_cell()));  // the rig is for 320x240
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("its rig is for 320x240 images, the family renders 640x480"),
            std::string::npos)
      << r.output;
  r = test::run_shell(kBin + "monitor-soak --family flicker");
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("--family needs --config"), std::string::npos) << r.output;
  r = test::run_shell(soak("--family flicker --size 320x240 --seconds 0", small_cell()));
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("--seconds"), std::string::npos) << r.output;
  r = test::run_shell(kBin + "monitor-soak --help");
  EXPECT_EQ(r.status, 0);
  EXPECT_NE(r.output.find("--family"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("3 --family: a frame less strict than the truth"), std::string::npos)
      << r.output;
}

}  // namespace
}  // namespace headloc
