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
//
//   monitor-soak --family machine_parts --config CELL.yml [--seed 2] [--seconds 900]
//                [--reset-at 0 --reset-at 10] [--cycle-seconds S] [--out DIR] [--json F]
//
// With --family (issue 12's false stops per hour): the scenario family rendered in memory as it
// plays (lib/testing sequence_loop.h: its cycle ray cast once, fresh sensor noise on every frame,
// nothing written but the logs), run through run_monitor_app exactly as `headloc-monitor --config
// CELL.yml --replay DIR --replay-rate max [--replay-reset-at N]` runs a rendered replay (the same
// config loading, start-up checks, perception, Monitor, replay clock and status log), and scored
// with lib/testing sequence_eval as monitor_eval scores it: false stops and slows per hour with
// the exact one-sided 95% Poisson bound. Progress on stderr.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <map>

#include <nlohmann/json.hpp>

#include "common/cli.h"
#include "head_perception.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/runner.h"
#include "headloc/skin/skin_model.h"
#include "headloc/testing/sequence_eval.h"
#include "headloc/testing/sequence_families.h"
#include "headloc/testing/sequence_loop.h"
#include "headloc/testing/synthetic_scene.h"
#include "monitor_app.h"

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

std::atomic<bool> g_stop{false};
std::atomic<bool> g_ended_early{false};  // the source ended before its frames: a limit or a signal
extern "C" void on_stop_signal(int) { g_stop = true; }

// Forwards to a source the caller keeps (run_monitor_app owns and destroys what it opens), and
// ends it early (kEnd) after max_wall_s of wall time or on SIGINT/SIGTERM: the frames played until
// then are scored.
class BorrowedSource : public FrameSource {
 public:
  BorrowedSource(FrameSource& s, double max_wall_s) : s_(s), max_wall_s_(max_wall_s) {}
  FrameRead read(std::chrono::milliseconds timeout) override {
    if (g_stop || (max_wall_s_ > 0 && wall_.elapsed_ms() > 1000.0 * max_wall_s_)) {
      g_ended_early = true;
      return {ReadStatus::kEnd, {}, ""};
    }
    return s_.read(timeout);
  }
  SourceStats stats() const override { return s_.stats(); }
  std::string describe() const override { return s_.describe(); }
  static bool ended_early() { return g_ended_early; }

 private:
  FrameSource& s_;
  double max_wall_s_;
  Stopwatch wall_;
};

constexpr int kExitLaxer = 3;  // a frame less strict than the truth, or a fault frame not FAULT

struct FamilySoak {
  std::string family;
  std::uint64_t seed = 1;
  double seconds = 60;
  double cycle_seconds = 0;  // 0: family_cycle_seconds(family, 10)
  double max_wall_s = 0;     // 0: no wall-time limit
  cv::Size size{640, 480};
  std::vector<std::uint64_t> resets;
  fs::path config, out, json;
};

double per_hour(int n, double hours) { return hours > 0 ? n / hours : 0; }

int run_family_soak(const FamilySoak& o) {
  SequenceOptions cycle;
  cycle.family = o.family;
  cycle.seed = o.seed;
  cycle.seconds = o.cycle_seconds > 0 ? o.cycle_seconds : family_cycle_seconds(o.family, 10.0);
  cycle.image_size = o.size;
  cycle.validate();
  require_option(std::isfinite(o.seconds) && o.seconds >= 1.0 / 30 && o.seconds <= 1e6, "--seconds",
                 std::to_string(o.seconds), "1/30 .. 1e6 s of monitor time");
  const MonitorConfig config = read_monitor_config(o.config);
  const auto frames = static_cast<std::uint64_t>(std::llround(o.seconds * 30.0));
  const SyntheticTextures tex =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  const HeadLibrary heads = load_head_library(fs::path(HEADLOC_SOURCE_DIR) / "data/heads");
  const Stopwatch wall;
  SequenceLoopSource source(cycle, frames, tex, &heads, [&](std::uint64_t k, std::uint64_t n) {
    if (k % 900 != 0 && k != n) return;
    const double s = wall.elapsed_ms() / 1000.0;
    std::fprintf(stderr,
                 "monitor-soak: %s seed %llu: frame %llu/%llu (%.1f of %.1f min of monitor "
                 "time), %.1f s wall, %.1f fps\n",
                 o.family.c_str(), static_cast<unsigned long long>(o.seed),
                 static_cast<unsigned long long>(k), static_cast<unsigned long long>(n),
                 static_cast<double>(k) / 1800.0, static_cast<double>(n) / 1800.0, s,
                 s > 0 ? static_cast<double>(k) / s : 0.0);
  });
  // The config must be this family's cell: its rig's image size and its hazard.
  const Rig rig = read_rig(config.rig);
  if (rig.image_size != source.renderer().rig().image_size)
    throw OptionError("--config " + o.config.string() + ": its rig is for " +
                      std::to_string(rig.image_size.width) + "x" +
                      std::to_string(rig.image_size.height) + " images, the family renders " +
                      std::to_string(cycle.image_size.width) + "x" +
                      std::to_string(cycle.image_size.height));
  const double hazard_off = cv::norm(config.hazard_left - source.renderer().hazard_left());
  if (hazard_off > 0.01)
    throw OptionError("--config " + o.config.string() + ": its hazard is " + fixed(hazard_off, 3) +
                      " m from the family's (" + fixed(source.renderer().hazard_left()[0], 4) +
                      ", " + fixed(source.renderer().hazard_left()[1], 4) + ", " +
                      fixed(source.renderer().hazard_left()[2], 4) +
                      "): not this family's cell (scripts/sequences.sh writes one)");
  fs::create_directories(o.out);
  MonitorAppOptions app;
  app.config = o.config;
  const double max_wall_s = o.max_wall_s;
  app.memory_replay = [&source, max_wall_s] {
    return std::make_unique<BorrowedSource>(source, max_wall_s);
  };
  app.replay_rate_fps = 0;  // max: the replay clock, as headloc-monitor --replay-rate max
  // Its budget: a rendered replay's frame period (33333333 ns steps), as headloc-monitor takes it.
  app.memory_replay_period_ms = 33.333333;
  app.replay_reset_frames = o.resets;
  app.status_log = o.out / "status.jsonl";
  app.events = o.out / "events.jsonl";
  app.metrics_period_s = 60;
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  int status = 0;
  try {
    status = run_monitor_app(app, std::cerr);
  } catch (const RunFailure& e) {
    std::cerr << "monitor-soak: the run failed: " << e.what() << "\n";
    return headloc::app::kExitError;
  }
  const double wall_s = wall.elapsed_ms() / 1000.0;
  const std::map<long, SafetyState> states = read_status_states(app.status_log);
  // Every frame the source delivered was judged (the lossless mailbox); a frame without a status
  // line would count as CLEAR (unanswered), so it is reported.
  const SequenceScore sc = score_sequence(source.truth(), states, config.zones, 1);
  const double hours = sc.duration_s / 3600.0;
  std::printf(
      "family %s seed %llu: %d frames = %.4f h of monitor time (a cycle of %d frames rendered "
      "once, fresh sensor noise on every frame), %.0f s wall (%.1f fps)\n"
      "false stops %d (%.2f/h, < %.2f/h at 95%%), false slows %d (%.2f/h, < %.2f/h at 95%%); "
      "stopped for nothing on %d frames (%.2f%%), slowed for nothing on %d (%.2f%%); laxer frames "
      "%d, fault frames missed %d/%d, frames without a status line %d%s\n",
      o.family.c_str(), static_cast<unsigned long long>(o.seed), sc.frames, hours,
      source.cycle_frames(), wall_s, wall_s > 0 ? sc.frames / wall_s : 0.0, sc.false_stops,
      per_hour(sc.false_stops, hours), poisson_upper_bound(sc.false_stops) / hours, sc.false_slows,
      per_hour(sc.false_slows, hours), poisson_upper_bound(sc.false_slows) / hours,
      sc.unneeded_stop_frames, sc.frames > 0 ? 100.0 * sc.unneeded_stop_frames / sc.frames : 0.0,
      sc.unneeded_slow_frames, sc.frames > 0 ? 100.0 * sc.unneeded_slow_frames / sc.frames : 0.0,
      sc.less_strict, sc.fault_frames_missed, sc.fault_frames, sc.unanswered,
      BorrowedSource::ended_early() ? " (ended early: --max-wall-s or a signal)" : "");
  if (!o.json.empty()) {
    nlohmann::ordered_json j;
    j["family"] = o.family;
    j["seed"] = o.seed;
    j["config"] = o.config.string();
    j["reset_at"] = o.resets;
    j["cycle_frames"] = source.cycle_frames();
    j["frames"] = sc.frames;
    j["hours"] = round_to(hours, 5);
    j["wall_s"] = round_to(wall_s, 1);
    j["false_stops"] = sc.false_stops;
    j["false_slows"] = sc.false_slows;
    j["false_stops_per_hour"] = round_to(per_hour(sc.false_stops, hours), 3);
    j["false_slows_per_hour"] = round_to(per_hour(sc.false_slows, hours), 3);
    j["false_stops_per_hour_upper95"] = round_to(poisson_upper_bound(sc.false_stops) / hours, 3);
    j["false_slows_per_hour_upper95"] = round_to(poisson_upper_bound(sc.false_slows) / hours, 3);
    j["unneeded_stop_frames"] = sc.unneeded_stop_frames;
    j["unneeded_slow_frames"] = sc.unneeded_slow_frames;
    j["less_strict_frames"] = sc.less_strict;
    j["fault_frames"] = sc.fault_frames;
    j["fault_frames_missed"] = sc.fault_frames_missed;
    j["unanswered_frames"] = sc.unanswered;
    j["ended_early"] = BorrowedSource::ended_early();
    j["seconds_asked"] = o.seconds;
    std::ofstream f(o.json);
    f << j.dump(2) << "\n";
    if (!f) throw FileError(o.json, "cannot write");
  }
  if (status != 0 || sc.unanswered > 0) return headloc::app::kExitError;
  return sc.less_strict == 0 && sc.fault_frames_missed == 0 ? 0 : kExitLaxer;
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t frames = 54000;
  std::string out_text = "/tmp/headloc-soak", config_text, replay_text;
  FamilySoak fam;
  std::string json_text, size_text;
  try {
    namespace po = boost::program_options;
    po::options_description desc("monitor-soak options");
    desc.add_options()("frames", po::value(&frames)->default_value(frames),
                       "frames to run (54000: 30 minutes at 30 fps)")(
        "out", po::value(&out_text)->default_value(out_text),
        "folder for the logs (emptied first)")("config", po::value(&config_text),
                                               "monitor config: the real pipeline (with --replay)")(
        "replay", po::value(&replay_text), "replay folder played in a loop (with --config)")(
        "family", po::value(&fam.family),
        "a scenario family rendered in memory (with --config, not --replay): the real pipeline "
        "as headloc-monitor --replay-rate max, scored against the family's truth")(
        "seed", po::value(&fam.seed)->default_value(fam.seed), "--family: the family's seed")(
        "seconds", po::value(&fam.seconds)->default_value(fam.seconds),
        "--family: monitor time to run, s (30 frames a second)")(
        "cycle-seconds", po::value(&fam.cycle_seconds)->default_value(0.0),
        "--family: length of the rendered cycle the frames repeat, s (0: the family's own, "
        "machine_parts 12 s, the others 10 s)")(
        "reset-at", po::value(&fam.resets)->composing(),
        "--family: the operator's reset at this frame (headloc-monitor --replay-reset-at; "
        "repeatable)")("json", po::value(&json_text), "--family: also write the figures as JSON")(
        "max-wall-s", po::value(&fam.max_wall_s)->default_value(0.0),
        "--family: end the run after this much wall time (0: none) and score the frames played "
        "until then (SIGINT and SIGTERM do the same)")(
        "size", po::value(&size_text)->default_value("640x480"),
        "--family: image size WIDTHxHEIGHT (the config's rig must be for it)");
    headloc::app::Program program;
    program.name = "monitor-soak";
    program.usage =
        "monitor-soak [--frames 54000] [--out DIR]\n"
        "       monitor-soak --config CELL.yml --replay DIR [--frames 54000] [--out DIR]\n"
        "       monitor-soak --config CELL.yml --family F [--seed S] [--seconds T] [--reset-at N "
        "...] [--out DIR] [--json FILE]";
    program.exit_statuses[1].meaning =
        "bad option or input, or the check failed (a status line or a state event lost)";
    program.exit_statuses.insert(
        program.exit_statuses.begin() + 2,
        {kExitLaxer,
         "--family: a frame less strict than the truth demands, or a fault frame not in FAULT"});
    program.exit_statuses.back().meaning =
        "any other error (--family: the monitor's run failed, or ended other than by the "
        "source's end)";
    po::variables_map vm;
    if (!headloc::app::parse_command_line(argc, argv, desc, vm, program)) return 0;
    if (!fam.family.empty()) {
      if (config_text.empty() || !replay_text.empty())
        throw headloc::OptionError("--family needs --config and no --replay");
      fam.config = config_text;
      fam.out = out_text;
      fam.json = json_text;
      if (std::sscanf(size_text.c_str(), "%dx%d", &fam.size.width, &fam.size.height) != 2)
        throw headloc::OptionError("--size '" + size_text + "': expected WIDTHxHEIGHT");
    } else if (config_text.empty() != replay_text.empty()) {
      throw headloc::OptionError("--config and --replay go together (or neither: scripted)");
    }
  } catch (const headloc::Error& e) {
    std::cerr << "monitor-soak: error: " << e.what() << "\n";
    return headloc::app::kExitBadInput;
  }
  if (!fam.family.empty()) {
    try {
      return run_family_soak(fam);
    } catch (const headloc::Error& e) {
      std::cerr << "monitor-soak: error: " << e.what() << "\n";
      return headloc::app::kExitBadInput;
    } catch (const std::exception& e) {
      std::cerr << "monitor-soak: error: " << e.what() << "\n";
      return headloc::app::kExitError;
    }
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
