#include "monitor_app.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <ostream>
#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "coverage_check.h"
#include "head_perception.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/iso13855.h"
#include "headloc/monitor/live_view.h"
#include "headloc/monitor/replay_clock.h"
#include "headloc/monitor/service_notify.h"
#include "headloc/monitor/view_server.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/skin/skin_model.h"
#include "setup.h"

namespace headloc {

namespace fs = std::filesystem;

void MonitorAppOptions::validate() const {
  require_option(!config.empty(), "--config", "''", "a monitor config file");
  if (print_iso13855) return;
  require_option(learn_background || print_coverage || commission.coverage_picture.empty(),
                 "--coverage-picture", commission.coverage_picture.string(),
                 "only with --learn-background or --print-coverage");
  if (print_coverage) {
    require_option(!learn_background && commission.locate_hazard_marker < 0, "--print-coverage",
                   "given", "without --learn-background and --locate-hazard-marker");
    return;
  }
  commission.validate();
  require_option(commission.locate_hazard_marker < 0 || !learn_background, "--locate-hazard-marker",
                 std::to_string(commission.locate_hazard_marker),
                 "either --locate-hazard-marker or --learn-background, not both");
  require_option(learn_background || commission.background_picture.empty(), "--background-picture",
                 commission.background_picture.string(), "only with --learn-background");
  require_option(learn_background || (!commission.write_floor && commission.floor_picture.empty()),
                 commission.write_floor ? "--write-floor" : "--floor-picture", "given",
                 "only with --learn-background");
  const bool cameras_given = !left_device.empty() || !right_device.empty();
  require_option(is_replay() || cameras_given, "--replay / --left-device", "none",
                 "a replay folder, or --left-device and --right-device");
  require_option(!is_replay() || !cameras_given, "--replay", replay.string(),
                 "either --replay or the cameras, not both");
  require_option(replay.empty() || !memory_replay, "--replay", replay.string(),
                 "either a replay folder or the tool's own replay, not both");
  require_option(
      !memory_replay || (memory_replay_period_ms > 0 && memory_replay_period_ms <= 60000),
      "memory_replay_period_ms", std::to_string(memory_replay_period_ms), "(0, 60000] ms");
  require_option(!memory_replay || replay_rate_fps == 0, "--replay-rate",
                 std::to_string(replay_rate_fps), "max for the tool's own replay");
  if (cameras_given) {
    require_option(!left_device.empty() && !right_device.empty(),
                   left_device.empty() ? "--left-device" : "--right-device", "''",
                   "both --left-device and --right-device");
    require_option(left_device != right_device, "--right-device", right_device,
                   "a different device than --left-device");
    cameras.validate();
  }
  require_option(replay_rate_fps >= 0 && replay_rate_fps <= 1000, "--replay-rate",
                 std::to_string(replay_rate_fps), "'max' or (0, 1000] fps");
  require_option(
      replay_budget_ms >= 0 && replay_budget_ms <= 60000, "--replay-budget-ms",
      std::to_string(replay_budget_ms),
      "a per-frame processing time in (0, 60000] ms, or 0 for the replay's frame period");
  require_option(metrics_period_s > 0, "--metrics-period", std::to_string(metrics_period_s),
                 "> 0 seconds");
  // Rehearsal only: a reset at a frame number means something only for a replay whose every
  // frame is processed; live, the operator presses the button.
  require_option(replay_reset_frames.empty() || (is_replay() && replay_rate_fps == 0),
                 "--replay-reset-at",
                 replay_reset_frames.empty() ? "" : std::to_string(replay_reset_frames.front()),
                 "only with --replay DIR and --replay-rate max (rehearsal: live, the operator "
                 "resets with the Modbus reset coil)");
  require_option(view == "none" || view == "window", "--view", view, "none or window");
  require_option(view_folder.empty() ||
                     (!learn_background && !print_coverage && commission.locate_hazard_marker < 0),
                 "--view-folder", view_folder.string(), "only while the monitor runs");
  LiveViewOptions lo;
  lo.max_fps = view_fps;
  lo.validate();
  require_option(view_port >= -1 && view_port <= 65535, "--view-port", std::to_string(view_port),
                 "1 to 65535 (0: any free port)");
  require_option(!setup || (!learn_background && commission.locate_hazard_marker < 0), "--setup",
                 "given",
                 "the monitor running (not with --learn-background or "
                 "--locate-hazard-marker)");
  require_option(setup || (setup_dir.empty() && setup_token.empty()), "--setup-dir",
                 setup_dir.string(), "only with --setup");
  require_option(view_token.empty() || view_token_file.empty(), "--view-token-file",
                 view_token_file.string(), "either --view-token or --view-token-file, not both");
  if (server_port() >= 0) {
    ViewServerOptions vo;
    vo.bind_address = view_bind;
    vo.port = server_port();
    vo.write_token = setup_token;
    vo.allow_remote = view_allow_remote;
    // The file is read at start-up; a valid stand-in lets the remote-needs-a-token check run.
    vo.token = view_token_file.empty() ? view_token : std::string(16, 'x');
    vo.validate();
  }
}

namespace {

std::unique_ptr<FrameSource> open_source(const MonitorAppOptions& o) {
  if (o.memory_replay) return o.memory_replay();
  if (!o.replay.empty()) {
    ReplayOptions ro;
    ro.rate_fps = o.replay_rate_fps;
    return std::make_unique<ReplaySource>(o.replay, ro);
  }
  return std::make_unique<V4l2PairSource>(o.left_device, o.right_device, o.cameras);
}

// The declared processing time of a frame for the replay clock (--replay-rate max): the option,
// or the replay's frame period (a machine that just keeps up with the camera).
double replay_budget_ms(const MonitorAppOptions& o) {
  if (o.replay_budget_ms > 0) return o.replay_budget_ms;
  if (o.memory_replay) return o.memory_replay_period_ms;
  std::vector<std::optional<std::int64_t>> times;
  for (const ReplayEntry& e : list_replay(o.replay)) times.push_back(e.t_left_ns);
  return 1000.0 * replay_frame_period_s(times, ReplayOptions{}.nominal_fps);
}

std::string size_text(cv::Size s) {
  return std::to_string(s.width) + "x" + std::to_string(s.height);
}

// A rig for another image size would fault every frame (or, rectified anyway, measure wrongly):
// refused before anything runs. Cameras: the size they are opened at; a replay: its first pair.
void check_image_size(const MonitorAppOptions& o, const Rig& rig, const fs::path& rig_file) {
  if (o.memory_replay) return;  // the tool renders at its rig's size (and checks it)
  if (o.replay.empty()) {
    const cv::Size cameras(o.cameras.camera.width, o.cameras.camera.height);
    if (cameras != rig.image_size)
      throw OptionError(
          "--width " + std::to_string(cameras.width) + " --height " +
          std::to_string(cameras.height) + ": the rig " + rig_file.string() + " is for " +
          size_text(rig.image_size) + " images; expected the cameras at the rig's size (--width " +
          std::to_string(rig.image_size.width) + " --height " +
          std::to_string(rig.image_size.height) + ") or a rig calibrated at " + size_text(cameras));
    return;
  }
  const std::vector<ReplayEntry> entries = list_replay(o.replay);
  for (const fs::path& image : {entries.front().left, entries.front().right}) {
    // An unreadable first frame is left to the run, where it is a frame fault like any other.
    const cv::Mat m = cv::imread(image.string(), cv::IMREAD_UNCHANGED);
    if (!m.empty() && m.size() != rig.image_size)
      throw FileError(image, "is " + size_text(m.size()) + ", but the rig " + rig_file.string() +
                                 " is for " + size_text(rig.image_size) +
                                 "; expected a replay recorded at the rig's image size");
  }
}

// Start-up check that a log can be written, so that a path nobody can write (a missing folder, a
// full disk, /dev/full) stops the program before it runs instead of failing at the first line.
// One newline is written and flushed, then cut off again for a regular file (its content stays as
// it was: the status log is emptied only once everything else has started); a device gets the
// newline, a FIFO only the open.
void check_log_writable(const fs::path& path, const std::string& option) {
  std::FILE* f = std::fopen(path.c_str(), "a");
  if (!f)
    throw FileError(path, "cannot be opened for writing (" + option + "): " + std::strerror(errno));
  struct stat st {};
  const bool got_stat = ::fstat(fileno(f), &st) == 0;
  int error = 0;
  if (!(got_stat && S_ISFIFO(st.st_mode))) {
    if (std::fputc('\n', f) == EOF || std::fflush(f) != 0) error = errno;
    if (!error && got_stat && S_ISREG(st.st_mode) && ::ftruncate(fileno(f), st.st_size) != 0)
      error = errno;
  }
  if (std::fclose(f) != 0 && !error) error = errno;
  if (error) throw FileError(path, "cannot be written (" + option + "): " + std::strerror(error));
}

// The token in a file (its first line, blanks around it removed): unlike --view-token, it does
// not show in the process list.
std::string read_view_token(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw FileError(file, "cannot read the live view's token file (--view-token-file)");
  std::string token;
  std::getline(in, token);
  const auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  while (!token.empty() && blank(token.back())) token.pop_back();
  std::size_t first = 0;
  while (first < token.size() && blank(token[first])) ++first;
  token.erase(0, first);
  if (token.empty())
    throw FileError(file, "the token file's first line is empty (--view-token-file)");
  return token;
}

void print_summary(const RunSummary& s, std::ostream& out) {
  out << std::fixed << std::setprecision(2);
  out << "frames " << s.frames << " (" << s.end_reason << "), final state "
      << to_string(s.final_state) << ", state changes " << s.state_changes << "\n";
  if (s.camera_losses)
    out << "camera lost " << s.camera_losses << " times, reopened " << s.camera_recoveries
        << " times\n";
  out << "source: " << s.source << "; mailbox dropped " << s.mailbox_dropped << ", timeouts "
      << s.timeouts << ", watchdog trips " << s.watchdog_trips << "\n";
  out << "processing ms: median " << s.processing.median_ms << ", p99 " << s.processing.p99_ms
      << ", max " << s.processing.max_ms << "; capture-to-output ms: median "
      << s.response.median_ms << ", p99 " << s.response.p99_ms << ", max " << s.response.max_ms
      << "; wall " << s.wall_s << " s\n";
}

// Attention on: each head's pose from the config's pose model (a missing or malformed model is a
// start-up error naming the file).
void enable_attention(const AttentionOptions& attention, const fs::path& config_file,
                      HeadPerception& perception) {
  if (!fs::exists(attention.pose_model))
    throw FileError(attention.pose_model, "no such pose model (key 'attention.pose_model' of " +
                                              config_file.string() + ")");
  PoseEstimatorOptions pose;
  pose.align = attention.pose_align;
  perception.enable_pose(PoseModel::read(attention.pose_model), pose);
}

SkinModel load_skin_model(const MonitorConfig& config, const fs::path& config_file) {
  if (config.skin_model.empty())
    throw FileError(config_file, "missing key 'skin_model' (the head search needs a skin model)");
  if (!fs::exists(config.skin_model))
    throw FileError(config.skin_model,
                    "no such skin model (key 'skin_model' of " + config_file.string() + ")");
  return read_skin_model(config.skin_model);
}

// --learn-background: the empty cell's background depth, written to the config's file.
int learn_background(const MonitorAppOptions& o, const MonitorConfig& config, const Rig& rig,
                     FrameSource& source, HeadPerception& perception, std::ostream& out,
                     const std::atomic<bool>* stop) {
  BackgroundLearner learner(config.presence);
  std::uint64_t heads_seen = 0;
  while (!learner.done() && !(stop && *stop)) {
    FrameRead r = source.read(std::chrono::milliseconds(1000));
    if (r.status == ReadStatus::kTimeout) continue;
    if (r.status == ReadStatus::kLost) throw Error("camera lost while learning: " + r.message);
    if (r.status == ReadStatus::kEnd) break;
    if (!r.frame.damage.empty()) continue;  // a damaged frame must not shape the background
    const PerceptionResult p = perception.process(r.frame, SearchPlan{});
    heads_seen += p.heads.size();
    learner.add(p.disparity, p.disparity_valid);
  }
  if (learner.frames() == 0) throw Error("learning the background: no frame was read");
  if (heads_seen > 0)
    out << "warning: " << heads_seen
        << " heads were seen while learning; the cell must be empty (learn again if a person "
           "was in view)\n";
  const BackgroundModel background = learner.finish();
  write_background(background, config.background);
  out << "background learned from " << learner.frames() << " frames: " << config.background.string()
      << "\n";
  if (!o.commission.background_picture.empty()) {
    save_image(o.commission.background_picture,
               draw_background_picture(rig, background, perception.left_rectified()));
    out << "background picture: " << o.commission.background_picture.string() << "\n";
  }
  // The floor from the same depth (commission.h): written into a rig that has none.
  std::unique_ptr<EventLog> events;
  if (!o.events.empty()) events = std::make_unique<EventLog>(o.events);
  propose_background_floor(o.commission, config, rig, background, perception.left_rectified(),
                           events.get(), out);
  // What the cameras see of the zones, on the floor the monitor will use (coverage_check.h).
  const std::optional<cv::Vec4d> floor =
      config.floor_plane ? config.floor_plane : read_rig(config.rig).floor_plane;
  if (!floor) {
    out << "coverage map: not computed: no floor plane (measure it, docs/commissioning.md)\n";
    return 0;
  }
  report_coverage(config, monitor_coverage(config, rig, *floor, &background),
                  o.commission.coverage_picture, events.get(), out);
  return 0;
}

std::optional<BackgroundModel> load_background(const MonitorConfig& config, const Rig& rig,
                                               std::ostream& out) {
  if (!fs::exists(config.background)) {
    out << "presence without a face is off: no background file " << config.background.string()
        << " (learn it with --learn-background from an empty cell)\n";
    return std::nullopt;
  }
  BackgroundModel background = read_background(config.background);
  if (background.image_size != rig.image_size)
    throw FileError(config.background,
                    "was learned at " + std::to_string(background.image_size.width) + "x" +
                        std::to_string(background.image_size.height) + ", the rig is for " +
                        std::to_string(rig.image_size.width) + "x" +
                        std::to_string(rig.image_size.height));
  return background;
}

// The outputs of a run and what owns them (started in order; the status log last).
struct AppOutputs {
  std::unique_ptr<JsonLinesFile> status;
  std::unique_ptr<EventLog> events;
  std::unique_ptr<MqttPublisher> mqtt;
  std::unique_ptr<ModbusServer> modbus;
  std::unique_ptr<ReplayRecorder> recorder;
  std::unique_ptr<LiveView> view;
  // The setup page (--setup): declared before the server, whose threads call it.
  std::unique_ptr<SetupState> setup_state;
  std::unique_ptr<SetupService> setup;
  std::string setup_token;
  std::unique_ptr<ViewServer> server;
  RunMetrics metrics;
  MonitorOutputs outputs;
};

void start_view(const MonitorAppOptions& o, const Monitor& monitor, AppOutputs& a,
                std::ostream& out) {
  if (o.view == "window" || o.server_port() >= 0 || !o.view_folder.empty()) {
    LiveViewOptions lo;
    lo.window = o.view == "window";
    lo.max_fps = o.view_fps;
    lo.folder = o.view_folder;
    a.view = std::make_unique<LiveView>(live_view_geometry(monitor), lo);
    a.outputs.view = a.view.get();
  }
  if (o.server_port() < 0) return;
  ViewServerOptions vo;
  vo.bind_address = o.view_bind;
  vo.port = o.server_port();
  vo.allow_remote = o.view_allow_remote;
  vo.token = o.view_token_file.empty() ? o.view_token : read_view_token(o.view_token_file);
  ViewServerContent content;
  RunMetrics* metrics = &a.metrics;
  content.metrics_json = [metrics] { return metrics_json(metrics->snapshot()); };
  content.state = [metrics] { return std::string(to_string(metrics->snapshot().state)); };
  if (a.setup) {
    vo.write_token = a.setup_token;
    SetupService* setup = a.setup.get();
    content.handle = [setup](const HttpRequest& r) { return setup->handle(r); };
  }
  a.server = std::make_unique<ViewServer>(vo, a.view.get(), content);
  if (!is_loopback_address(o.view_bind))
    out << "warning: the live view listens on " << o.view_bind << ":" << a.server->port()
        << ", not on loopback: whoever reaches it with the token sees the camera picture of the "
           "cell and the monitor's state; it is plain HTTP, so the token and the picture can be "
           "read on the network (prefer --view-bind 127.0.0.1 and an SSH tunnel)"
        << std::endl;
  out << "live view: http://" << o.view_bind << ":" << a.server->port()
      << "/ (stream /stream.mjpg, snapshot /snapshot.jpg, metrics /metrics"
      << (vo.token.empty() ? "" : "; each needs the token") << ")" << std::endl;
  if (!a.setup) return;
  const std::string url =
      "http://" + o.view_bind + ":" + std::to_string(a.server->port()) + "/setup/";
  out << "setup page: " << url << " (saving needs the write token printed on stderr; what is "
      << "saved applies at the next start)" << std::endl;
  // The token only on stderr: stdout may go to a log that others read.
  std::cerr << "setup page write token: " << a.setup_token << "\nopen " << url
            << "#token=" << a.setup_token << std::endl;
}

void start_outputs(const MonitorAppOptions& o, const MonitorConfig& config, const Monitor& monitor,
                   AppOutputs& a, std::ostream& out) {
  if (!o.events.empty()) a.outputs.events = (a.events = std::make_unique<EventLog>(o.events)).get();
  if (config.mqtt) {
    a.outputs.mqtt = (a.mqtt = std::make_unique<MqttPublisher>(*config.mqtt)).get();
    out << "mqtt: " << config.mqtt->host << ":" << config.mqtt->port << " topics "
        << config.mqtt->topic_prefix << "/{state,event,online}\n";
  }
  if (config.modbus) {
    a.outputs.modbus = (a.modbus = std::make_unique<ModbusServer>(*config.modbus)).get();
    out << "modbus: listening on " << config.modbus->bind_address << ":" << a.modbus->port()
        << "\n";
    if (const std::string w = modbus_remote_warning(*config.modbus); !w.empty()) out << w << "\n";
  }
  if (monitor.separation_enabled())
    out << "separation: on (ISO/TS 15066), robot speed from "
        << (config.modbus ? "Modbus holding registers 10 and 11"
                          : "nowhere (no outputs.modbus): always robot_max_speed_mps")
        << "\n";
  if (!o.record.empty()) {
    a.outputs.recorder = (a.recorder = std::make_unique<ReplayRecorder>(o.record)).get();
    a.recorder->copy_rig(config.rig);
  }
  a.outputs.metrics = &a.metrics;
  start_view(o, monitor, a, out);
  // The status log is emptied last, once the source and every other output have started: a
  // start-up failure (a Modbus port in use, say) leaves the previous run's log as it was.
  if (!o.status_log.empty())
    a.outputs.status_log = (a.status = std::make_unique<JsonLinesFile>(o.status_log, true)).get();
}

void warn_short_stop_zone(const MonitorConfig& config, const std::optional<StopZoneCheck>& zone,
                          EventLog* events, std::ostream& out) {
  if (!zone || !zone->short_zone) return;
  out << "WARNING: ==========================================================================\n"
      << "WARNING: " << config.file.string() << ": " << zone->message << ".\n"
      << "WARNING: running anyway because the config sets allow_short_stop_zone: true.\n"
      << "WARNING: ==========================================================================\n"
      << std::flush;
  if (events)
    events->log(0, "short_stop_zone",
                nlohmann::ordered_json{{"zone", zone->stop_zone->name},
                                       {"reach_m", round_to(zone->reach_m, 3)},
                                       {"minimum_m", round_to(zone->minimum_m, 3)},
                                       {"allow_short_stop_zone", true}});
}

RunOptions run_options(const MonitorAppOptions& o, const MonitorConfig& config,
                       const std::atomic<bool>* stop, std::atomic<bool>* metrics_request,
                       std::atomic<bool>* relearn_request) {
  RunOptions ro;
  ro.lossless = o.is_replay() && o.replay_rate_fps == 0;
  if (ro.lossless) ro.replay_budget_ms = replay_budget_ms(o);
  ro.replay_reset_frames = o.replay_reset_frames;
  ro.max_frames = o.max_frames;
  ro.metrics_period_s = o.metrics_period_s;
  ro.stop = stop;
  ro.metrics_request = metrics_request;
  ro.relearn_request = relearn_request;
  ro.background_path = config.background;
  if (!o.is_replay() && !o.exit_on_camera_loss)
    ro.reopen_source = [&o]() -> std::unique_ptr<FrameSource> {
      return std::make_unique<V4l2PairSource>(o.left_device, o.right_device, o.cameras);
    };
  return ro;
}

// From here on the monitor runs: what ends it by an exception has published FAULT first (the run
// loop does), and gets its own exit status (3: an output failed, 4: anything else).
RunSummary run_or_fail(Monitor& monitor, FrameSource& source, PerceptionPipeline& perception,
                       MonitorOutputs& outputs, const RunOptions& ro) {
  try {
    return run_monitor(monitor, source, perception, outputs, ro);
  } catch (const OutputError& e) {
    throw RunFailure(kExitOutputFailed, e.what());
  } catch (const std::exception& e) {
    throw RunFailure(kExitUnexpected, e.what());
  } catch (...) {
    throw RunFailure(kExitUnexpected, "an exception that is not a std::exception");
  }
}

}  // namespace

int run_monitor_app(const MonitorAppOptions& o, std::ostream& out, const std::atomic<bool>* stop,
                    std::atomic<bool>* metrics_request, std::atomic<bool>* relearn_request) {
  o.validate();
  const MonitorConfig config = read_monitor_config(o.config);
  if (o.print_iso13855) {
    out << describe_iso13855(config);
    return 0;
  }
  if (!fs::exists(config.rig))
    throw FileError(config.rig, "no such rig file (key 'rig' of " + o.config.string() + ")");
  const Rig rig = read_rig(config.rig);
  if (o.print_coverage) {  // the saved background, if any; no source
    const cv::Vec4d floor = resolve_floor_plane(config, rig.floor_plane);
    const std::optional<BackgroundModel> background = load_background(config, rig, out);
    std::unique_ptr<EventLog> events;
    if (!o.events.empty()) events = std::make_unique<EventLog>(o.events);
    report_coverage(config,
                    monitor_coverage(config, rig, floor, background ? &*background : nullptr),
                    o.commission.coverage_picture, events.get(), out);
    return kExitOk;
  }
  // Everything that can be refused is checked before a camera is opened or a log is touched.
  check_image_size(o, rig, config.rig);
  if (o.commission.locate_hazard_marker >= 0) {  // needs neither floor nor skin model
    const std::unique_ptr<FrameSource> source = open_source(o);
    std::unique_ptr<EventLog> events;
    if (!o.events.empty()) events = std::make_unique<EventLog>(o.events);
    locate_hazard_from_marker(o.commission, config, rig, *source, events.get(), out);
    return kExitOk;
  }
  // The floor the monitor measures on, also given to the head search (so that a config's
  // floor_plane overrides the rig's everywhere); a flipped one is refused here. Learning the
  // background needs no floor, but a flipped one is refused there too.
  Rig perception_rig = rig;
  std::optional<StopZoneCheck> stop_zone;
  std::optional<BackgroundModel> background;
  std::optional<CoverageCheck> coverage;
  if (!o.learn_background || config.floor_plane || rig.floor_plane)
    perception_rig.floor_plane = resolve_floor_plane(config, rig.floor_plane);
  if (!o.learn_background) {
    stop_zone = enforce_stop_zone(config);
    // Without a background the check sees the cameras' view only (and says so): a stop zone out
    // of view is refused all the same; static objects are checked once one is learned.
    background = load_background(config, rig, out);
    coverage = enforce_coverage(config, monitor_coverage(config, rig, *perception_rig.floor_plane,
                                                         background ? &*background : nullptr));
    if (!background)
      out << "coverage: the stop zones' view checked without a background: static objects that "
             "hide part of them are not checked until --learn-background\n";
    if (!o.events.empty()) check_log_writable(o.events, "--events");
    if (!o.status_log.empty()) check_log_writable(o.status_log, "--status-log");
  }
  const SkinModel skin = load_skin_model(config, o.config);
  // The cameras first: a missing device is reported before the pipeline's tables are built.
  const std::unique_ptr<FrameSource> source = open_source(o);
  HeadPerception perception(perception_rig, skin, monitor_pipeline_options(config.heads));
  if (config.attention) enable_attention(*config.attention, o.config, perception);
  out << "source: " << source->describe() << "\npipeline: " << perception.describe() << "\n";
  if (o.learn_background) return learn_background(o, config, rig, *source, perception, out, stop);

  Monitor monitor(config, rig, std::move(background));
  AppOutputs a;
  std::optional<SetupPerception> setup_perception;
  if (o.setup) {
    a.setup_state = std::make_unique<SetupState>();
    SetupServiceOptions so;
    so.config_file = o.config;
    so.events_file = o.events;
    so.files_dir = find_setup_files(o.setup_dir);
    a.setup = std::make_unique<SetupService>(so, config, rig, monitor.floor_plane(),
                                             monitor.background(), *a.setup_state);
    a.setup_token = o.setup_token.empty() ? random_write_token() : o.setup_token;
    setup_perception.emplace(perception, *a.setup_state);
  }
  start_outputs(o, config, monitor, a, out);
  warn_short_stop_zone(config, stop_zone, a.events.get(), out);
  warn_coverage(config, *coverage, a.events.get(), std::cerr);
  RunOptions ro = run_options(o, config, stop, metrics_request, relearn_request);
  if (a.setup_state) {
    SetupState* state = a.setup_state.get();
    ro.on_step = [state](const MonitorStep& step, const StereoFrame*) { state->set_step(step); };
  }
  perception.warm_up();
  // systemd (Type=notify): ready now; WATCHDOG=1 from the run loop's watchdog while the steps are
  // on time. Nothing without NOTIFY_SOCKET.
  ServiceNotifier notifier;
  ro.on_healthy = [&notifier] { notifier.watchdog(); };
  notifier.ready("monitoring " + source->describe());
  PerceptionPipeline& pipeline =
      setup_perception ? static_cast<PerceptionPipeline&>(*setup_perception) : perception;
  const RunSummary summary = run_or_fail(monitor, *source, pipeline, a.outputs, ro);
  if (a.setup_state && stop && !*stop) {
    // The page stays up on the last frame: a replay of the empty cell is enough to set zones.
    a.setup_state->set_ended(summary.end_reason);
    out << "the source ended (" << summary.end_reason
        << "); the setup page stays up until SIGINT or SIGTERM" << std::endl;
    while (!*stop) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  notifier.stopping();
  if (a.server) a.server->stop();
  if (a.view) a.view->stop();
  print_summary(summary, out);
  if (a.view && !o.view_folder.empty())
    out << "live view pictures: " << a.view->written() << " written to " << o.view_folder.string()
        << " (" << a.view->folder_failures() << " failed, "
        << a.view->submitted() - a.view->rendered() << " not rendered: replaced by a newer one)\n";
  return summary.camera_lost ? kExitCameraLost : kExitOk;
}

}  // namespace headloc
