#include "headloc/monitor/config.h"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

namespace fs = std::filesystem;

namespace {

// Reads typed values out of YAML nodes, with messages "<file>: <key> = <value>: expected ...".
class Reader {
 public:
  explicit Reader(fs::path file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& key, const YAML::Node& node,
                         const std::string& expected) const {
    std::string value;
    try {
      YAML::Emitter e;
      e << YAML::Flow << node;
      value = e.c_str();
    } catch (const std::exception&) {
      value = "?";
    }
    std::string where;
    if (node.Mark().line >= 0) where = " (line " + std::to_string(node.Mark().line + 1) + ")";
    throw FileError(file_, key + " = " + value + where + ": expected " + expected);
  }

  // Checks the keys of a map against the allowed ones.
  void only_keys(const YAML::Node& map, const std::string& prefix,
                 const std::set<std::string>& allowed) const {
    if (!map.IsMap()) fail(prefix.empty() ? "(top level)" : prefix, map, "a map of keys");
    for (const auto& kv : map) {
      const std::string key = kv.first.as<std::string>();
      if (!allowed.count(key)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        throw FileError(file_, "unknown key '" + (prefix.empty() ? key : prefix + "." + key) + "'" +
                                   line_of(kv.first) + "; expected one of: " + list);
      }
    }
  }

  double number(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, n, "a number");
    try {
      const double v = n.as<double>();
      if (!std::isfinite(v)) fail(key, n, "a finite number");
      return v;
    } catch (const YAML::Exception&) {
      fail(key, n, "a number");
    }
  }
  int integer(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, n, "an integer");
    try {
      return n.as<int>();
    } catch (const YAML::Exception&) {
      fail(key, n, "an integer");
    }
  }
  bool boolean(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, n, "true or false");
    try {
      return n.as<bool>();
    } catch (const YAML::Exception&) {
      fail(key, n, "true or false");
    }
  }
  std::string text(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, n, "a string");
    return n.as<std::string>();
  }
  fs::path path(const YAML::Node& n, const std::string& key) const {
    const std::string t = text(n, key);
    if (t.empty()) fail(key, n, "a file name");
    const fs::path p(t);
    return p.is_absolute() ? p : file_.parent_path() / p;
  }
  template <int N>
  cv::Vec<double, N> vec(const YAML::Node& n, const std::string& key) const {
    if (!n.IsSequence() || n.size() != N)
      fail(key, n, "a list of " + std::to_string(N) + " numbers");
    cv::Vec<double, N> v;
    for (int i = 0; i < N; ++i) v[i] = number(n[i], key + "[" + std::to_string(i) + "]");
    return v;
  }

  std::string line_of(const YAML::Node& n) const {
    return n.Mark().line >= 0 ? " (line " + std::to_string(n.Mark().line + 1) + ")" : "";
  }
  const fs::path& file() const { return file_; }

 private:
  fs::path file_;
};

// Runs an options struct's validate() and re-throws with the file name.
template <typename T>
void validate_in(const T& options, const fs::path& file) {
  try {
    options.validate();
  } catch (const FileError&) {
    throw;
  } catch (const Error& e) {
    throw FileError(file, e.what());
  }
}

ZoneKind parse_kind(const Reader& r, const YAML::Node& n, const std::string& key) {
  const std::string t = r.text(n, key);
  if (t == "warning") return ZoneKind::kWarning;
  if (t == "slow") return ZoneKind::kSlow;
  if (t == "stop") return ZoneKind::kStop;
  r.fail(key, n, "warning, slow or stop");
}

}  // namespace

void Iso13855Options::validate() const {
  require_option(std::isfinite(machine_stop_time_ms) && machine_stop_time_ms >= 0,
                 "iso13855.machine_stop_time_ms", std::to_string(machine_stop_time_ms), ">= 0 ms");
  require_option(std::isfinite(monitor_response_time_ms) && monitor_response_time_ms > 0,
                 "iso13855.monitor_response_time_ms", std::to_string(monitor_response_time_ms),
                 "> 0 ms");
  require_option(std::isfinite(intrusion_distance_mm) && intrusion_distance_mm >= 0,
                 "iso13855.intrusion_distance_mm", std::to_string(intrusion_distance_mm),
                 ">= 0 mm");
}

void MqttOptions::validate() const {
  require_option(!host.empty(), "outputs.mqtt.host", "''", "a host name or address");
  require_option(port >= 1 && port <= 65535, "outputs.mqtt.port", std::to_string(port),
                 "1 to 65535");
  const bool prefix_ok = !topic_prefix.empty() &&
                         topic_prefix.find_first_of("+#") == std::string::npos &&
                         topic_prefix.front() != '/' && topic_prefix.back() != '/';
  require_option(prefix_ok, "outputs.mqtt.topic_prefix", "'" + topic_prefix + "'",
                 "a topic without wildcards (+ #) and without a leading or trailing '/'");
  require_option(qos >= 0 && qos <= 2, "outputs.mqtt.qos", std::to_string(qos), "0, 1 or 2");
  require_option(keepalive_s >= 5 && keepalive_s <= 3600, "outputs.mqtt.keepalive_s",
                 std::to_string(keepalive_s), "5 to 3600 seconds");
  require_option(reconnect_max_s >= 1 && reconnect_max_s <= 3600, "outputs.mqtt.reconnect_max_s",
                 std::to_string(reconnect_max_s), "1 to 3600 seconds");
  require_option(reconnect_min_s >= 1 && reconnect_min_s <= reconnect_max_s,
                 "outputs.mqtt.reconnect_min_s", std::to_string(reconnect_min_s),
                 "1 to reconnect_max_s seconds");
}

void ModbusOptions::validate() const {
  int a, b, c, d;
  char tail;
  const bool ipv4 =
      std::sscanf(bind_address.c_str(), "%d.%d.%d.%d%c", &a, &b, &c, &d, &tail) == 4 && a >= 0 &&
      a <= 255 && b >= 0 && b <= 255 && c >= 0 && c <= 255 && d >= 0 && d <= 255;
  require_option(ipv4, "outputs.modbus.bind_address", "'" + bind_address + "'",
                 "an IPv4 address such as 127.0.0.1");
  require_option(port >= 0 && port <= 65535, "outputs.modbus.port", std::to_string(port),
                 "1 to 65535 (0: any free port)");
  require_option(unit_id >= 0 && unit_id <= 247, "outputs.modbus.unit_id", std::to_string(unit_id),
                 "0 to 247");
  require_option(max_clients >= 1 && max_clients <= 32, "outputs.modbus.max_clients",
                 std::to_string(max_clients), "1 to 32");
}

void HeadSettings::validate() const {
  if (score_threshold)
    require_option(*score_threshold >= -1 && *score_threshold <= 1, "heads.score_threshold",
                   std::to_string(*score_threshold), "-1..1");
  if (min_below_fill)
    require_option(*min_below_fill >= 0 && *min_below_fill <= 1, "heads.min_below_fill",
                   std::to_string(*min_below_fill), "0..1");
  if (max_level_share)
    require_option(*max_level_share >= 0 && *max_level_share <= 1, "heads.max_level_share",
                   std::to_string(*max_level_share), "0..1");
}

void MonitorConfig::validate() const {
  for (int i = 0; i < 3; ++i)
    require_option(std::isfinite(hazard_left[i]), "hazard", std::to_string(hazard_left[i]),
                   "finite metres");
  if (floor_plane) {
    const cv::Vec4d& p = *floor_plane;
    const double norm = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    require_option(std::abs(norm - 1.0) < 1e-3, "floor_plane", "|n| = " + std::to_string(norm),
                   "[nx, ny, nz, d] with a unit normal");
  }
  validate_zones(zones);
  state_machine.validate();
  faults.validate();
  tracking.validate();
  roi.validate();
  presence.validate();
  iso13855.validate();
  heads.validate();
  if (mqtt) mqtt->validate();
  if (modbus) modbus->validate();
}

MonitorConfig parse_monitor_config(const std::string& yaml_text, const fs::path& file) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw FileError(file, std::string("not valid YAML: ") + e.what());
  }
  if (!root || root.IsNull()) throw FileError(file, "is empty; expected a monitor configuration");
  const Reader r(file);
  r.only_keys(
      root, "",
      {"rig", "skin_model", "background", "hazard", "floor_plane", "zones", "hold_time_s",
       "restart_interlock", "faults", "tracking", "presence", "iso13855", "heads", "outputs"});
  MonitorConfig c;
  c.file = file;
  auto required = [&](const char* key) {
    const YAML::Node n = root[key];
    if (!n) throw FileError(file, std::string("missing key '") + key + "'");
    return n;
  };
  c.rig = r.path(required("rig"), "rig");
  if (root["skin_model"]) c.skin_model = r.path(root["skin_model"], "skin_model");
  c.background = root["background"] ? r.path(root["background"], "background")
                                    : file.parent_path() / "background.yml";
  c.hazard_left = r.vec<3>(required("hazard"), "hazard");
  if (root["floor_plane"]) c.floor_plane = r.vec<4>(root["floor_plane"], "floor_plane");

  const YAML::Node zones = required("zones");
  if (!zones.IsSequence()) r.fail("zones", zones, "a list of {name, kind, distance_m or box}");
  if (zones.size() == 0) r.fail("zones", zones, "at least one zone");
  for (std::size_t i = 0; i < zones.size(); ++i) {
    const std::string key = "zones[" + std::to_string(i) + "]";
    const YAML::Node z = zones[i];
    r.only_keys(z, key, {"name", "kind", "distance_m", "box"});
    for (const char* k : {"name", "kind"})
      if (!z[k]) throw FileError(file, key + ": missing key '" + k + "'" + r.line_of(z));
    if (!z["distance_m"] == !z["box"])
      throw FileError(file, key +
                                (z["box"] ? ": both 'distance_m' and 'box'"
                                          : ": missing key 'distance_m' (or 'box')") +
                                r.line_of(z) +
                                "; expected one of them: a disc (distance_m) or a box");
    Zone zone;
    zone.name = r.text(z["name"], key + ".name");
    zone.kind = parse_kind(r, z["kind"], key + ".kind");
    if (z["distance_m"]) {
      zone.distance_m = r.number(z["distance_m"], key + ".distance_m");
      if (zone.distance_m <= 0)
        r.fail(key + ".distance_m", z["distance_m"], "a positive distance in metres");
    } else {
      const YAML::Node b = z["box"];
      r.only_keys(b, key + ".box", {"x", "y"});
      for (const char* k : {"x", "y"})
        if (!b[k])
          throw FileError(file, key + ".box: missing key '" + k + "'" + r.line_of(b) +
                                    "; expected {x: [min, max], y: [min, max]} in metres");
      const cv::Vec2d x = r.vec<2>(b["x"], key + ".box.x");
      const cv::Vec2d y = r.vec<2>(b["y"], key + ".box.y");
      if (!(x[0] < x[1])) r.fail(key + ".box.x", b["x"], "[min, max] with min < max, metres");
      if (!(y[0] < y[1])) r.fail(key + ".box.y", b["y"], "[min, max] with min < max, metres");
      zone.box = FloorBox{x[0], x[1], y[0], y[1]};
    }
    c.zones.push_back(zone);
  }
  if (root["hold_time_s"])
    c.state_machine.hold_time_s = r.number(root["hold_time_s"], "hold_time_s");
  if (root["restart_interlock"])
    c.state_machine.restart_interlock = r.boolean(root["restart_interlock"], "restart_interlock");

  if (const YAML::Node f = root["faults"]) {
    r.only_keys(f, "faults",
                {"frame_deadline_ms", "max_skew_ms", "black_level", "saturated_level",
                 "saturated_fraction", "frozen_diff", "frozen_frames", "min_disparity_coverage",
                 "max_processing_ms", "watchdog_ms", "sample_stride", "repeated_rows_share",
                 "coverage_bands", "min_band_coverage"});
    FaultOptions& o = c.faults;
    auto num = [&](const char* k, double& v) {
      if (f[k]) v = r.number(f[k], std::string("faults.") + k);
    };
    auto integer = [&](const char* k, int& v) {
      if (f[k]) v = r.integer(f[k], std::string("faults.") + k);
    };
    num("frame_deadline_ms", o.frame_deadline_ms);
    num("max_skew_ms", o.max_skew_ms);
    num("black_level", o.black_level);
    num("saturated_level", o.saturated_level);
    num("saturated_fraction", o.saturated_fraction);
    num("frozen_diff", o.frozen_diff);
    integer("frozen_frames", o.frozen_frames);
    num("min_disparity_coverage", o.min_disparity_coverage);
    num("max_processing_ms", o.max_processing_ms);
    num("watchdog_ms", o.watchdog_ms);
    integer("sample_stride", o.sample_stride);
    num("repeated_rows_share", o.repeated_rows_share);
    integer("coverage_bands", o.coverage_bands);
    num("min_band_coverage", o.min_band_coverage);
  }
  if (const YAML::Node t = root["tracking"]) {
    r.only_keys(t, "tracking",
                {"accel_noise", "measurement_noise_m", "initial_velocity_std", "gate_m", "min_hits",
                 "max_missed", "head_size_m", "roi_margin", "full_search_every"});
    auto num = [&](const char* k, double& v) {
      if (t[k]) v = r.number(t[k], std::string("tracking.") + k);
    };
    auto integer = [&](const char* k, int& v) {
      if (t[k]) v = r.integer(t[k], std::string("tracking.") + k);
    };
    num("accel_noise", c.tracking.accel_noise);
    num("measurement_noise_m", c.tracking.measurement_noise_m);
    num("initial_velocity_std", c.tracking.initial_velocity_std);
    num("gate_m", c.tracking.gate_m);
    integer("min_hits", c.tracking.min_hits);
    integer("max_missed", c.tracking.max_missed);
    num("head_size_m", c.roi.head_size_m);
    num("roi_margin", c.roi.margin);
    integer("full_search_every", c.roi.full_search_every);
  }
  if (const YAML::Node p = root["presence"]) {
    r.only_keys(p, "presence",
                {"stride", "learn_frames", "min_valid_share", "margin_px", "min_height_m",
                 "max_height_m", "cell_m", "min_points_per_cell", "min_volume_m3"});
    PresenceOptions& o = c.presence;
    auto num = [&](const char* k, double& v) {
      if (p[k]) v = r.number(p[k], std::string("presence.") + k);
    };
    auto integer = [&](const char* k, int& v) {
      if (p[k]) v = r.integer(p[k], std::string("presence.") + k);
    };
    integer("stride", o.stride);
    integer("learn_frames", o.learn_frames);
    num("min_valid_share", o.min_valid_share);
    num("margin_px", o.margin_px);
    num("min_height_m", o.min_height_m);
    num("max_height_m", o.max_height_m);
    num("cell_m", o.cell_m);
    integer("min_points_per_cell", o.min_points_per_cell);
    num("min_volume_m3", o.min_volume_m3);
  }
  if (const YAML::Node h = root["heads"]) {
    r.only_keys(h, "heads", {"score_threshold", "min_below_fill", "max_level_share"});
    auto num = [&](const char* k, std::optional<double>& v) {
      if (h[k]) v = r.number(h[k], std::string("heads.") + k);
    };
    num("score_threshold", c.heads.score_threshold);
    num("min_below_fill", c.heads.min_below_fill);
    num("max_level_share", c.heads.max_level_share);
  }
  if (const YAML::Node i = root["iso13855"]) {
    r.only_keys(i, "iso13855",
                {"machine_stop_time_ms", "monitor_response_time_ms", "intrusion_distance_mm"});
    auto num = [&](const char* k, double& v) {
      if (i[k]) v = r.number(i[k], std::string("iso13855.") + k);
    };
    num("machine_stop_time_ms", c.iso13855.machine_stop_time_ms);
    num("monitor_response_time_ms", c.iso13855.monitor_response_time_ms);
    num("intrusion_distance_mm", c.iso13855.intrusion_distance_mm);
  }
  if (const YAML::Node o = root["outputs"]) {
    r.only_keys(o, "outputs", {"mqtt", "modbus"});
    if (const YAML::Node m = o["mqtt"]) {
      MqttOptions mq;
      if (!m.IsNull()) {
        r.only_keys(m, "outputs.mqtt",
                    {"host", "port", "topic_prefix", "qos", "client_id", "keepalive_s",
                     "reconnect_min_s", "reconnect_max_s"});
        if (m["host"]) mq.host = r.text(m["host"], "outputs.mqtt.host");
        if (m["port"]) mq.port = r.integer(m["port"], "outputs.mqtt.port");
        if (m["topic_prefix"])
          mq.topic_prefix = r.text(m["topic_prefix"], "outputs.mqtt.topic_prefix");
        if (m["qos"]) mq.qos = r.integer(m["qos"], "outputs.mqtt.qos");
        if (m["client_id"]) mq.client_id = r.text(m["client_id"], "outputs.mqtt.client_id");
        if (m["keepalive_s"])
          mq.keepalive_s = r.integer(m["keepalive_s"], "outputs.mqtt.keepalive_s");
        if (m["reconnect_min_s"])
          mq.reconnect_min_s = r.integer(m["reconnect_min_s"], "outputs.mqtt.reconnect_min_s");
        if (m["reconnect_max_s"])
          mq.reconnect_max_s = r.integer(m["reconnect_max_s"], "outputs.mqtt.reconnect_max_s");
      }
      c.mqtt = mq;
    }
    if (const YAML::Node m = o["modbus"]) {
      ModbusOptions mb;
      if (!m.IsNull()) {
        r.only_keys(m, "outputs.modbus", {"bind_address", "port", "unit_id", "max_clients"});
        if (m["bind_address"])
          mb.bind_address = r.text(m["bind_address"], "outputs.modbus.bind_address");
        if (m["port"]) mb.port = r.integer(m["port"], "outputs.modbus.port");
        if (m["unit_id"]) mb.unit_id = r.integer(m["unit_id"], "outputs.modbus.unit_id");
        if (m["max_clients"])
          mb.max_clients = r.integer(m["max_clients"], "outputs.modbus.max_clients");
      }
      c.modbus = mb;
    }
  }
  validate_in(c, file);
  return c;
}

MonitorConfig read_monitor_config(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "cannot be read (no such file?)");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_monitor_config(ss.str(), path);
}

cv::Vec4d resolve_floor_plane(const MonitorConfig& config,
                              const std::optional<cv::Vec4d>& rig_floor_plane) {
  if (config.floor_plane) return *config.floor_plane;
  if (rig_floor_plane) return *rig_floor_plane;
  throw Error(config.file.string() + ": no floor plane: the rig " + config.rig.string() +
              " has no floor_plane and the config gives none (floor_plane: [nx, ny, nz, d], "
              "left rectified frame, n up); distances to the hazard are measured on the floor");
}

}  // namespace headloc
