// Soak: 30 minutes of monitor time (54000 frames at 30 fps) through the run loop, as fast as the
// machine goes. Frames cycle through a few rendered pairs (different sensor noise, so nothing
// looks frozen); the perception is scripted (a person walking in and out of the zones every 10 s),
// so the soak exercises the monitor, logs and Modbus server, not the vision. Prints the resident
// memory at the start, after warm-up and at the end, and checks that every state change of the
// status log has its event in the event log.
//
//   monitor-soak [--frames 54000] [--out /tmp/headloc-soak]
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "headloc/monitor/runner.h"
#include "headloc/testing/synthetic_scene.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

double rss_mb() {
  std::ifstream statm("/proc/self/statm");
  long pages = 0, resident = 0;
  statm >> pages >> resident;
  return static_cast<double>(resident) * static_cast<double>(sysconf(_SC_PAGESIZE)) / 1048576.0;
}

class CyclingSource : public FrameSource {
 public:
  CyclingSource(std::vector<SyntheticScene> scenes, std::uint64_t frames)
      : scenes_(std::move(scenes)), frames_(frames) {}
  FrameRead read(std::chrono::milliseconds) override {
    FrameRead r;
    if (stats_.delivered >= frames_) {
      r.status = ReadStatus::kEnd;
      return r;
    }
    const SyntheticScene& s = scenes_[stats_.delivered % scenes_.size()];
    r.status = ReadStatus::kFrame;
    r.frame.left = s.left;
    r.frame.right = s.right;
    r.frame.t_left_ns = r.frame.t_right_ns = steady_now_ns();
    r.frame.name = std::to_string(stats_.delivered);
    r.frame.sequence = stats_.delivered;
    r.frame.recording_time_s = static_cast<double>(stats_.delivered) / 30.0;
    ++stats_.delivered;
    return r;
  }
  SourceStats stats() const override { return stats_; }
  std::string describe() const override { return "soak cycle"; }

 private:
  std::vector<SyntheticScene> scenes_;
  std::uint64_t frames_;
  SourceStats stats_;
};

// A person 4 m from the hazard walking to 0.5 m and back every 10 s (300 frames).
class ScriptedPerception : public PerceptionPipeline {
 public:
  explicit ScriptedPerception(cv::Vec3d hazard) : hazard_(hazard) {}
  PerceptionResult process(const StereoFrame& frame, const SearchPlan&) override {
    const double i = static_cast<double>(frame.sequence % 300);
    const double d = 0.5 + 3.5 * std::abs(i - 150.0) / 150.0;
    PerceptionResult r;
    r.heads.push_back({hazard_ + cv::Vec3d(d, 0, 0), {}, 1.0});
    r.disparity_coverage = 0.8;
    return r;
  }
  std::string describe() const override { return "scripted walk"; }

 private:
  cv::Vec3d hazard_;
};

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t frames = 54000;
  fs::path out = "/tmp/headloc-soak";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::string(argv[i]) == "--frames") frames = std::stoull(argv[i + 1]);
    if (std::string(argv[i]) == "--out") out = argv[i + 1];
  }
  fs::remove_all(out);
  fs::create_directories(out);
  const SyntheticTextures tex =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  SyntheticSceneOptions o;
  o.image_size = {640, 480};
  std::vector<SyntheticScene> scenes;
  for (int k = 0; k < 4; ++k) {
    o.seed = static_cast<std::uint64_t>(k + 1);
    scenes.push_back(render_scene(o, tex));
  }
  const Rig rig = scenes[0].rig;
  MonitorConfig c;
  c.file = out / "cell.yml";
  c.hazard_left = {0, 0.5, 3.0};
  c.zones = {{"approach", ZoneKind::kWarning, 2.6},
             {"near", ZoneKind::kSlow, 1.8},
             {"danger", ZoneKind::kStop, 1.0}};
  c.state_machine.hold_time_s = 0.5;
  c.state_machine.restart_interlock = false;
  c.faults.max_processing_ms = 1000;
  c.faults.frame_deadline_ms = 1000;
  Monitor monitor(c, rig, std::nullopt);
  CyclingSource source(scenes, frames);
  ScriptedPerception perception(c.hazard_left);
  JsonLinesFile status(out / "status.jsonl", true);
  EventLog events(out / "events.jsonl");
  ModbusOptions mb;
  mb.port = 0;
  ModbusServer modbus(mb);
  MonitorOutputs outputs{&status, &events, nullptr, &modbus, nullptr};
  RunOptions ro;
  ro.lossless = true;
  ro.metrics_period_s = 60;
  double rss_start = rss_mb(), rss_warm = 0;
  ro.on_step = [&](const MonitorStep& step, const StereoFrame*) {
    if (step.index == 1000) rss_warm = rss_mb();
  };
  const RunSummary s = run_monitor(monitor, source, perception, outputs, ro);
  const double rss_end = rss_mb();
  // Every state change in the status log has its event.
  std::ifstream st(out / "status.jsonl"), ev(out / "events.jsonl");
  std::string line, prev;
  std::uint64_t changes = 0, state_events = 0, lines = 0;
  while (std::getline(st, line)) {
    const auto p = line.find("\"state\": ");
    const std::string state = line.substr(p, line.find(',', p) - p);
    if (lines++ && state != prev) ++changes;
    prev = state;
  }
  while (std::getline(ev, line))
    if (line.find("\"event\": \"state\"") != std::string::npos) ++state_events;
  std::cout << "frames " << s.frames << " (" << frames / 30.0 / 60.0 << " min of monitor time) in "
            << s.wall_s << " s; processing median " << s.processing.median_ms << " ms, p99 "
            << s.processing.p99_ms << " ms\n"
            << "resident memory MB: start " << rss_start << ", after 1000 frames " << rss_warm
            << ", end " << rss_end << "\n"
            << "status lines " << lines << ", state changes " << changes << ", state events "
            << state_events << " (the first event is FAULT -> first state)\n";
  return (lines == s.frames && state_events == changes + 1) ? 0 : 1;
}
