#include "monitor_app.h"

#include <filesystem>
#include <iomanip>
#include <ostream>

#include "head_perception.h"
#include "headloc/core/error.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/iso13855.h"
#include "headloc/monitor/live_view.h"
#include "headloc/monitor/view_server.h"
#include "headloc/skin/skin_model.h"

namespace headloc {

namespace fs = std::filesystem;

void MonitorAppOptions::validate() const {
  require_option(!config.empty(), "--config", "''", "a monitor config file");
  if (print_iso13855) return;
  const bool cameras_given = !left_device.empty() || !right_device.empty();
  require_option(!replay.empty() || cameras_given, "--replay / --left-device", "none",
                 "a replay folder, or --left-device and --right-device");
  require_option(replay.empty() || !cameras_given, "--replay", replay.string(),
                 "either --replay or the cameras, not both");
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
  require_option(metrics_period_s > 0, "--metrics-period", std::to_string(metrics_period_s),
                 "> 0 seconds");
  require_option(view == "none" || view == "window", "--view", view, "none or window");
  LiveViewOptions lo;
  lo.max_fps = view_fps;
  lo.validate();
  require_option(view_port >= -1 && view_port <= 65535, "--view-port", std::to_string(view_port),
                 "1 to 65535 (0: any free port)");
  if (view_port >= 0) {
    ViewServerOptions vo;
    vo.bind_address = view_bind;
    vo.port = view_port;
    vo.validate();
  }
}

namespace {

std::unique_ptr<FrameSource> open_source(const MonitorAppOptions& o) {
  if (!o.replay.empty()) {
    ReplayOptions ro;
    ro.rate_fps = o.replay_rate_fps;
    return std::make_unique<ReplaySource>(o.replay, ro);
  }
  return std::make_unique<V4l2PairSource>(o.left_device, o.right_device, o.cameras);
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

}  // namespace

int run_monitor_app(const MonitorAppOptions& o, std::ostream& out, const std::atomic<bool>* stop,
                    std::atomic<bool>* metrics_request) {
  o.validate();
  const MonitorConfig config = read_monitor_config(o.config);
  if (o.print_iso13855) {
    out << describe_iso13855(config);
    return 0;
  }
  if (!fs::exists(config.rig))
    throw FileError(config.rig, "no such rig file (key 'rig' of " + o.config.string() + ")");
  const Rig rig = read_rig(config.rig);
  if (config.skin_model.empty())
    throw FileError(o.config, "missing key 'skin_model' (the head search needs a skin model)");
  if (!fs::exists(config.skin_model))
    throw FileError(config.skin_model,
                    "no such skin model (key 'skin_model' of " + o.config.string() + ")");
  const SkinModel skin = read_skin_model(config.skin_model);
  // The cameras first: a missing device is reported before the pipeline's tables are built.
  const std::unique_ptr<FrameSource> source = open_source(o);
  HeadPerception perception(rig, skin, monitor_pipeline_options(config.heads));
  out << "source: " << source->describe() << "\npipeline: " << perception.describe() << "\n";

  if (o.learn_background) {
    BackgroundLearner learner(config.presence);
    std::uint64_t heads_seen = 0;
    while (!learner.done() && !(stop && *stop)) {
      FrameRead r = source->read(std::chrono::milliseconds(1000));
      if (r.status == ReadStatus::kTimeout) continue;
      if (r.status == ReadStatus::kLost) throw Error("camera lost while learning: " + r.message);
      if (r.status == ReadStatus::kEnd) break;
      if (!r.frame.damage.empty()) continue;  // a damaged frame must not shape the background
      const PerceptionResult p = perception.process(r.frame, SearchPlan{});
      heads_seen += p.heads.size();
      learner.add(p.disparity);
    }
    if (learner.frames() == 0) throw Error("learning the background: no frame was read");
    if (heads_seen > 0)
      out << "warning: " << heads_seen
          << " heads were seen while learning; the cell must be empty (learn again if a person "
             "was in view)\n";
    write_background(learner.finish(), config.background);
    out << "background learned from " << learner.frames()
        << " frames: " << config.background.string() << "\n";
    return 0;
  }

  std::optional<BackgroundModel> background;
  if (fs::exists(config.background)) {
    background = read_background(config.background);
    if (background->image_size != rig.image_size)
      throw FileError(config.background,
                      "was learned at " + std::to_string(background->image_size.width) + "x" +
                          std::to_string(background->image_size.height) + ", the rig is for " +
                          std::to_string(rig.image_size.width) + "x" +
                          std::to_string(rig.image_size.height));
  } else {
    out << "presence without a face is off: no background file " << config.background.string()
        << " (learn it with --learn-background from an empty cell)\n";
  }
  Monitor monitor(config, rig, background);

  std::unique_ptr<JsonLinesFile> status;
  std::unique_ptr<EventLog> events;
  std::unique_ptr<MqttPublisher> mqtt;
  std::unique_ptr<ModbusServer> modbus;
  std::unique_ptr<ReplayRecorder> recorder;
  MonitorOutputs outputs;
  if (!o.status_log.empty())
    outputs.status_log = (status = std::make_unique<JsonLinesFile>(o.status_log, true)).get();
  if (!o.events.empty()) outputs.events = (events = std::make_unique<EventLog>(o.events)).get();
  if (config.mqtt) {
    outputs.mqtt = (mqtt = std::make_unique<MqttPublisher>(*config.mqtt)).get();
    out << "mqtt: " << config.mqtt->host << ":" << config.mqtt->port << " topics "
        << config.mqtt->topic_prefix << "/{state,event,online}\n";
  }
  if (config.modbus) {
    outputs.modbus = (modbus = std::make_unique<ModbusServer>(*config.modbus)).get();
    out << "modbus: listening on " << config.modbus->bind_address << ":" << modbus->port() << "\n";
  }
  if (!o.record.empty()) {
    outputs.recorder = (recorder = std::make_unique<ReplayRecorder>(o.record)).get();
    recorder->copy_rig(config.rig);
  }
  RunMetrics metrics;
  outputs.metrics = &metrics;
  std::unique_ptr<LiveView> view;
  std::unique_ptr<ViewServer> server;
  if (o.view == "window" || o.view_port >= 0) {
    LiveViewOptions lo;
    lo.window = o.view == "window";
    lo.max_fps = o.view_fps;
    view = std::make_unique<LiveView>(live_view_geometry(monitor), lo);
    outputs.view = view.get();
  }
  if (o.view_port >= 0) {
    ViewServerOptions vo;
    vo.bind_address = o.view_bind;
    vo.port = o.view_port;
    ViewServerContent content;
    content.metrics_json = [&metrics] { return metrics_json(metrics.snapshot()); };
    content.state = [&metrics] { return std::string(to_string(metrics.snapshot().state)); };
    server = std::make_unique<ViewServer>(vo, view.get(), content);
    out << "live view: http://" << o.view_bind << ":" << server->port()
        << "/ (stream /stream.mjpg, snapshot /snapshot.jpg, metrics /metrics)" << std::endl;
  }
  RunOptions ro;
  ro.lossless = !o.replay.empty() && o.replay_rate_fps == 0;
  ro.max_frames = o.max_frames;
  ro.metrics_period_s = o.metrics_period_s;
  ro.stop = stop;
  ro.metrics_request = metrics_request;
  if (o.replay.empty() && !o.exit_on_camera_loss)
    ro.reopen_source = [&o]() -> std::unique_ptr<FrameSource> {
      return std::make_unique<V4l2PairSource>(o.left_device, o.right_device, o.cameras);
    };
  perception.warm_up();
  const RunSummary summary = run_monitor(monitor, *source, perception, outputs, ro);
  if (server) server->stop();
  if (view) view->stop();
  print_summary(summary, out);
  return summary.camera_lost ? 2 : 0;
}

}  // namespace headloc
