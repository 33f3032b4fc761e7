// The rendered walk-ins of the run-loop tests (walkin_test, separation_run_test,
// attack_frames_test): one person walking along a path, rendered frame by frame (lib/testing),
// written to a replay folder with the renderer's truth as the perception; the status and event logs
// of a run; the status log read back. Perception from the truth checks the monitor, not the vision.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <regex>
#include <string>
#include <vector>

#include "../common/rendered_scenes.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/runner.h"

namespace headloc::testing_walk {

// The renderer's ground truth as the pipeline's output, per frame name.
class TruthPerception : public PerceptionPipeline {
 public:
  std::map<std::string, PerceptionResult> truth;
  bool report_heads = true;  // false: the disparity only (a person seen from behind)
  PerceptionResult process(const StereoFrame& frame, const SearchPlan&) override {
    PerceptionResult r = truth.at(frame.name);
    if (!report_heads) r.heads.clear();
    return r;
  }
  std::string describe() const override { return "ground truth"; }
};

// A scene's truth as perception: its person's head (when its centre is in the image, with
// confidence 1) and the disparity.
inline PerceptionResult truth_of(const SyntheticScene& s) {
  PerceptionResult r;
  if (s.heads[0].in_image) r.heads.push_back({s.heads[0].center_left, s.heads[0].box_left, 1.0});
  r.disparity = s.disparity;
  return r;
}

// A walk: frame i shows one person with the feet at person_floor(i), rendered with sensor noise
// seed first_seed + i.
struct Walk {
  int frames = 0;
  std::function<cv::Point2d(int)> person_floor;  // world floor position, metres
  std::uint64_t first_seed = 0;
};

// Renders each frame of the walk in the scene o and passes it to on_frame(i, scene).
template <typename OnFrame>
void render_walk(SyntheticSceneOptions o, const Walk& walk, OnFrame&& on_frame) {
  for (int i = 0; i < walk.frames; ++i) {
    SyntheticPerson p;
    p.floor_xy_m = walk.person_floor(i);
    o.people = {p};
    o.seed = walk.first_seed + static_cast<std::uint64_t>(i);
    on_frame(i, render_scene(o, testing_scenes::face_textures()));
  }
}

struct RecordedWalk {
  Rig rig;
  TruthPerception perception;
};

// The walk into a replay folder (ReplayRecorder): both cameras at 1 s + i period_ns, the right
// image black on the frames right_black names (none when it is empty).
inline RecordedWalk record_walk(const std::filesystem::path& dir, const SyntheticSceneOptions& o,
                                const Walk& walk, std::int64_t period_ns,
                                const std::function<bool(int)>& right_black = {}) {
  RecordedWalk w;
  ReplayRecorder rec(dir);
  render_walk(o, walk, [&](int i, const SyntheticScene& s) {
    StereoFrame f;
    f.left = s.left;
    f.right =
        right_black && right_black(i) ? cv::Mat::zeros(s.right.size(), s.right.type()) : s.right;
    f.t_left_ns = f.t_right_ns = 1000000000LL + i * period_ns;
    w.perception.truth[rec.write(f)] = truth_of(s);
    w.rig = s.rig;
  });
  return w;
}

// The cell of a run on a walk in folder dir: the hazard and the zones, and fault limits that a
// slow test machine (ASan) does not trip. The state machine is the test's to set.
inline MonitorConfig walk_config(const std::filesystem::path& dir, const cv::Vec3d& hazard_left,
                                 std::vector<Zone> zones) {
  MonitorConfig c;
  c.file = dir / "cell.yml";
  c.hazard_left = hazard_left;
  c.zones = std::move(zones);
  c.faults.frame_deadline_ms = 2000;
  c.faults.max_processing_ms = 2000;
  c.faults.watchdog_ms = 5000;
  return c;
}

// The status log (status.jsonl) and the event log (events.jsonl) of a run in folder out.
struct RunLogs {
  JsonLinesFile status;
  EventLog events;
  MonitorOutputs outputs;
  explicit RunLogs(const std::filesystem::path& out)
      : status(out / "status.jsonl", true), events(out / "events.jsonl") {
    outputs.status_log = &status;
    outputs.events = &events;
  }
  RunLogs(const RunLogs&) = delete;
  RunLogs& operator=(const RunLogs&) = delete;
};

// One line of the status log; matched false (and the line in faults) where it is not of the
// form the monitor writes.
struct StatusRow {
  std::string frame, state;
  std::optional<double> nearest;
  std::string faults;
  bool matched = false;
};

inline std::vector<StatusRow> read_status(const std::filesystem::path& p) {
  std::ifstream in(p);
  const std::regex re(
      R"re(^\{"frame": "(\d+)", "state": "([A-Z]+)", "nearest_m": (null|[0-9.]+), "faults": \[(.*)\]\}$)re");
  std::vector<StatusRow> rows;
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (!std::regex_match(line, m, re)) {
      rows.push_back({"?", "?", std::nullopt, line, false});
      continue;
    }
    rows.push_back({m[1], m[2],
                    m[3] == "null" ? std::nullopt : std::optional<double>(std::stod(m[3])), m[4],
                    true});
  }
  return rows;
}

}  // namespace headloc::testing_walk
