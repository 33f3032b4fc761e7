// Issue 12, item 5: with --replay-rate max the time-based faults are judged on the replay's clock
// and a declared budget, so one replay run through the real program gives a byte-identical status
// log on an idle machine and on one whose cores are all kept busy.
//
// The config's time limits (max_processing_ms 20, frame_deadline_ms 40, watchdog_ms 40) are below
// what the real pipeline takes on a loaded machine, so judged on the wall clock the loaded run
// would overrun, go stale and trip the watchdog; on the replay clock it must not.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>
#include <vector>

#include "../common/temp_dir.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/testing/synthetic_scene.h"
#include "test_servers.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using testing_servers::run_command;

constexpr int kFrames = 10, kBlack = 4, kGapBefore = 7;

struct Cell {
  fs::path dir, replay, config;
};

// A person walking from 3.4 m to 1.6 m of the hazard; the right camera black on one frame; a
// 300 ms pause in the recording before frame kGapBefore (frame_stale steps on the replay clock).
const Cell& cell() {
  static const Cell made = [] {
    Cell c;
    c.dir = test::process_temp_dir("headloc_determinism");
    c.replay = c.dir / "replay";
    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
    SyntheticSceneOptions o;
    o.threads = 2;
    ReplayRecorder rec(c.replay);
    Rig rig;
    for (int i = 0; i < kFrames; ++i) {
      SyntheticPerson p;
      p.floor_xy_m = {0.0, 4.4 - 0.2 * i};
      o.people = {p};
      o.seed = static_cast<std::uint64_t>(i) + 1;
      const SyntheticScene s = render_scene(o, tex);
      rig = s.rig;
      const std::int64_t t = i * 33333333LL + (i >= kGapBefore ? 300000000LL : 0);
      StereoFrame f{s.left,      i == kBlack ? cv::Mat::zeros(s.right.size(), CV_8UC3) : s.right,
                    t,
                    t + 2000000,  // 2 ms skew, as recorded
                    "",          0,
                    std::nullopt};
      rec.write(f);
    }
    write_rig(rig, c.dir / "rig.yml");
    c.config = c.dir / "cell.yml";
    std::ofstream(c.config) << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                            << "/models/skin_default.yml\nhazard: [0, 0.5, 2.5]\nzones:\n"
                               "  - {name: approach, kind: warning, distance_m: 2.6}\n"
                               "  - {name: danger, kind: stop, distance_m: 1.6}\n"
                               "hold_time_s: 0.05\nrestart_interlock: false\n"
                               "faults: {max_processing_ms: 20, frame_deadline_ms: 40, "
                               "watchdog_ms: 40}\n"
                               // 23% of the stop zone out of view (coverage.h): warned only
                               "coverage: {warn_only: true}\n";
    return c;
  }();
  return made;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

// The event log's state, fault, track and reset events (the metrics and stop events carry wall
// time by design: processing milliseconds).
std::string judged_events(const fs::path& events) {
  std::string out;
  for (const std::string& l : lines_of(read_file(events)))
    if (l.find("\"event\": \"metrics\"") == std::string::npos &&
        l.find("\"event\": \"stop\"") == std::string::npos)
      out += std::regex_replace(l, std::regex(", \"wall\": \"[^\"]*\""), "") + "\n";
  return out;
}

// Runs the program on the replay; returns its output.
std::string run_replay(const Cell& c, const std::string& name, const std::string& extra) {
  const fs::path status = c.dir / (name + "_status.jsonl");
  const fs::path events = c.dir / (name + "_events.jsonl");
  fs::remove(events);
  std::string output;
  const int rc =
      run_command(std::string(HEADLOC_MONITOR_BIN) + " --config " + c.config.string() +
                      " --replay " + c.replay.string() + " --replay-rate max" + " --status-log " +
                      status.string() + " --events " + events.string() + " " + extra,
                  &output);
  EXPECT_EQ(rc, 0) << output;
  return output;
}

// Keeps every core busy while it lives (twice as many spinning threads as cores).
class CpuLoad {
 public:
  CpuLoad() {
    const unsigned n = 2 * std::max(1u, std::thread::hardware_concurrency());
    for (unsigned i = 0; i < n; ++i)
      threads_.emplace_back([this] {
        volatile std::uint64_t x = 0;
        while (!stop_.load(std::memory_order_relaxed)) x = x + 1;
      });
  }
  ~CpuLoad() {
    stop_ = true;
    for (std::thread& t : threads_) t.join();
  }

 private:
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
};

TEST(ReplayDeterminism, TheStatusLogIsByteIdenticalOnAnIdleAndOnALoadedMachine) {
  const Cell& c = cell();
  const std::string idle_out = run_replay(c, "idle", "--replay-budget-ms 10");
  std::string loaded_out;
  {
    const CpuLoad load;
    loaded_out = run_replay(c, "loaded", "--replay-budget-ms 10");
  }
  std::printf("idle run: %sloaded run: %s",
              idle_out.substr(idle_out.rfind("processing ms")).c_str(),
              loaded_out.substr(loaded_out.rfind("processing ms")).c_str());
  const std::string idle = read_file(c.dir / "idle_status.jsonl");
  const std::string loaded = read_file(c.dir / "loaded_status.jsonl");
  EXPECT_EQ(idle, loaded);
  EXPECT_EQ(judged_events(c.dir / "idle_events.jsonl"),
            judged_events(c.dir / "loaded_events.jsonl"));

  // One line per frame (no watchdog line), FAULT on the black frame, and none of the wall-clock
  // faults that the real pipeline's time would have raised against these limits.
  const std::vector<std::string> lines = lines_of(idle);
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(kFrames)) << idle;
  EXPECT_NE(lines[kBlack].find("\"state\": \"FAULT\""), std::string::npos) << lines[kBlack];
  EXPECT_NE(lines[kBlack].find("right_black"), std::string::npos) << lines[kBlack];
  EXPECT_EQ(idle.find("processing_overrun"), std::string::npos) << idle;
  EXPECT_EQ(idle.find("frame_stale"), std::string::npos) << idle;
  EXPECT_EQ(idle.find("watchdog"), std::string::npos) << idle;
  // The pause in the recording is frame_stale on the replay clock (frameless steps: event log).
  const std::string events = read_file(c.dir / "idle_events.jsonl");
  EXPECT_NE(events.find("\"code\": \"frame_stale\", \"detail\": \"no frame for 40 ms of the "
                        "replay's time (a gap in the recording)\", \"active\": true"),
            std::string::npos)
      << events;
  EXPECT_NE(events.find("\"clock\": \"replay, budget 10.0 ms per frame\""), std::string::npos)
      << events;
}

TEST(ReplayDeterminism, ADeclaredBudgetOverTheLimitsFaultsEveryFrameTheSameWay) {
  // 50 ms per frame: over max_processing_ms (20) and watchdog_ms (40), and frames queue up (30 fps
  // recorded), so each frame is also stale; the watchdog makes its own step (a status line) before
  // each frame's.
  const Cell& c = cell();
  run_replay(c, "slow", "--replay-budget-ms 50");
  const std::vector<std::string> lines = lines_of(read_file(c.dir / "slow_status.jsonl"));
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(2 * kFrames));
  for (int i = 0; i < kFrames; ++i) {
    const std::string& trip = lines[2 * i];
    const std::string& frame = lines[2 * i + 1];
    char name[8];
    std::snprintf(name, sizeof(name), "%04d", i);
    EXPECT_EQ(trip,
              "{\"frame\": \"" + std::string(name) +
                  "\", \"state\": \"FAULT\", \"nearest_m\": null, \"faults\": [\"watchdog\"]}");
    EXPECT_NE(frame.find("\"state\": \"FAULT\""), std::string::npos) << frame;
    EXPECT_NE(frame.find("processing_overrun"), std::string::npos) << frame;
    EXPECT_NE(frame.find("\"watchdog\""), std::string::npos) << frame;
    EXPECT_NE(frame.find("frame_stale"), std::string::npos) << frame;  // 50 ms old at least
  }
}

}  // namespace
}  // namespace headloc
