// Soak: 30 minutes of monitor time (54000 frames at 30 fps) through the run loop, as fast as the
// machine goes. Frames cycle through a few rendered pairs (different sensor noise, so nothing
// looks frozen); the perception is scripted (a person walking in and out of the zones every 10 s),
// so the soak exercises the monitor, logs and Modbus server, not the vision. Prints the resident
// memory at the start, after warm-up and at the end, and checks that every state change of the
// status log has its event in the event log.
//
//   monitor-soak [--frames 54000] [--out /tmp/headloc-soak]
//   monitor-soak --config CELL.yml --replay DIR [--frames 54000] [--out DIR]
//
// With --config and --replay the soak runs the real pipeline (rectify, SAD, skin, heads, presence
// with the config's learned background) on the replay, played in a loop as one long recording
// (recording times continue across loops), instead of the scripted perception.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "common/cli.h"
#include "head_perception.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/runner.h"
#include "headloc/skin/skin_model.h"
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

// A replay folder played again and again: frame names and recording times continue.
class LoopingReplay : public FrameSource {
 public:
  LoopingReplay(fs::path dir, std::uint64_t frames) : dir_(std::move(dir)), frames_(frames) {
    open();
  }
  FrameRead read(std::chrono::milliseconds timeout) override {
    if (stats_.delivered >= frames_) return {ReadStatus::kEnd, {}, ""};
    FrameRead r = replay_->read(timeout);
    if (r.status == ReadStatus::kEnd) {
      offset_s_ = last_t_ + 1.0 / 30.0;
      open();
      r = replay_->read(timeout);
    }
    if (r.status != ReadStatus::kFrame) return r;
    last_t_ = offset_s_ + r.frame.recording_time_s.value_or(0.0);
    r.frame.recording_time_s = last_t_;
    r.frame.name = std::to_string(stats_.delivered);
    r.frame.sequence = stats_.delivered++;
    return r;
  }
  SourceStats stats() const override { return stats_; }
  std::string describe() const override { return "replay " + dir_.string() + " in a loop"; }

 private:
  void open() { replay_ = std::make_unique<ReplaySource>(dir_); }
  fs::path dir_;
  std::uint64_t frames_;
  std::unique_ptr<ReplaySource> replay_;
  double offset_s_ = 0, last_t_ = 0;
  SourceStats stats_;
};

// A person 4 m from the hazard walking to 0.5 m and back every 10 s (300 frames).
class ScriptedPerception : public PerceptionPipeline {
 public:
  explicit ScriptedPerception(const cv::Vec3d& hazard) : hazard_(hazard) {}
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
  std::string out_text = "/tmp/headloc-soak", config_text, replay_text;
  try {
    namespace po = boost::program_options;
    po::options_description desc("monitor-soak options");
    desc.add_options()("frames", po::value(&frames)->default_value(frames),
                       "frames to run (54000: 30 minutes at 30 fps)")(
        "out", po::value(&out_text)->default_value(out_text),
        "folder for the logs (emptied first)")("config", po::value(&config_text),
                                               "monitor config: the real pipeline (with --replay)")(
        "replay", po::value(&replay_text), "replay folder played in a loop (with --config)");
    headloc::app::Program program;
    program.name = "monitor-soak";
    program.usage =
        "monitor-soak [--frames 54000] [--out DIR]\n"
        "       monitor-soak --config CELL.yml --replay DIR [--frames 54000] [--out DIR]";
    program.exit_statuses[1].meaning =
        "bad option or input, or the check failed (a status line or a state event lost)";
    po::variables_map vm;
    if (!headloc::app::parse_command_line(argc, argv, desc, vm, program)) return 0;
    if (config_text.empty() != replay_text.empty())
      throw headloc::OptionError("--config and --replay go together (or neither: scripted)");
  } catch (const headloc::Error& e) {
    std::cerr << "monitor-soak: error: " << e.what() << "\n";
    return headloc::app::kExitBadInput;
  }
  const fs::path out = out_text, config_path = config_text, replay = replay_text;
  const bool real = !config_path.empty() && !replay.empty();
  fs::remove_all(out);
  fs::create_directories(out);
  try {
    std::unique_ptr<Monitor> monitor_ptr;
    std::unique_ptr<FrameSource> source_ptr;
    std::unique_ptr<PerceptionPipeline> perception_ptr;
    if (real) {
      const MonitorConfig c = read_monitor_config(config_path);
      const Rig rig = read_rig(c.rig);
      monitor_ptr = std::make_unique<Monitor>(c, rig, read_background(c.background));
      source_ptr = std::make_unique<LoopingReplay>(replay, frames);
      auto hp = std::make_unique<HeadPerception>(rig, read_skin_model(c.skin_model));
      hp->warm_up();
      perception_ptr = std::move(hp);
    }
    if (!real) {  // the scripted soak: rendered pairs cycling, a scripted walk
      const SyntheticTextures tex =
          load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
      SyntheticSceneOptions o;
      o.image_size = {640, 480};
      std::vector<SyntheticScene> scenes;
      for (int k = 0; k < 4; ++k) {
        o.seed = static_cast<std::uint64_t>(k) + 1;
        scenes.push_back(render_scene(o, tex));
      }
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
      c.faults.watchdog_ms = 1000;  // not shorter than the frame deadline
      monitor_ptr = std::make_unique<Monitor>(c, scenes[0].rig, std::nullopt);
      source_ptr = std::make_unique<CyclingSource>(std::move(scenes), frames);
      perception_ptr = std::make_unique<ScriptedPerception>(c.hazard_left);
    }
    Monitor& monitor = *monitor_ptr;
    FrameSource& source = *source_ptr;
    PerceptionPipeline& perception = *perception_ptr;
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
    std::cout << "frames " << s.frames << " (" << frames / 30.0 / 60.0
              << " min of monitor time) in " << s.wall_s << " s; processing median "
              << s.processing.median_ms << " ms, p99 " << s.processing.p99_ms << " ms\n"
              << "resident memory MB: start " << rss_start << ", after 1000 frames " << rss_warm
              << ", end " << rss_end << "\n"
              << "status lines " << lines << ", state changes " << changes << ", state events "
              << state_events << " (the first event is FAULT -> first state)\n";
    std::cout << "perception: " << perception.describe() << "; source: " << source.describe()
              << "; mailbox dropped " << s.mailbox_dropped << "\n";
    return (lines == s.frames && state_events == changes + 1) ? 0 : 1;
  } catch (const std::exception& e) {
    std::cerr << "monitor-soak: error: " << e.what() << "\n";
    return 1;
  }
}
