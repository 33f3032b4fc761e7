#include "headloc/monitor/config.h"

#include <arpa/inet.h>
#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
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
    refuse_leading_zero(n, key);
    try {
      const double v = n.as<double>();
      if (!std::isfinite(v)) fail(key, n, "a finite number");
      return v;
    } catch (const YAML::Exception&) {
      fail(key, n, "a number");
    }
  }
  // Integers are decimal. yaml-cpp's as<int> reads "0x1F" as hex and "01502" as octal (834), so
  // the text is parsed here: an optional sign, then digits, no leading zero.
  int integer(const YAML::Node& n, const std::string& key) const {
    if (!n.IsScalar()) fail(key, n, "an integer");
    refuse_leading_zero(n, key);
    const std::string& t = n.Scalar();
    const std::size_t first = !t.empty() && (t[0] == '-' || t[0] == '+') ? 1 : 0;
    if (first == t.size() || t.find_first_not_of("0123456789", first) != std::string::npos)
      fail(key, n, "an integer");
    long long v = 0;
    for (std::size_t i = first; i < t.size(); ++i) {
      v = v * 10 + (t[i] - '0');
      if (v > std::numeric_limits<int>::max()) fail(key, n, "an integer of at most 10 digits");
    }
    return static_cast<int>(t[0] == '-' ? -v : v);
  }
  // "01502" is 1502 to a person, 834 to a YAML 1.1 reader (octal) and to yaml-cpp's as<int>: an
  // ambiguous number is refused rather than guessed (a safety config's values must mean one thing).
  void refuse_leading_zero(const YAML::Node& n, const std::string& key) const {
    const std::string& t = n.Scalar();
    std::size_t i = !t.empty() && (t[0] == '-' || t[0] == '+') ? 1 : 0;
    if (i + 1 < t.size() && t[i] == '0' && std::isdigit(static_cast<unsigned char>(t[i + 1])))
      fail(key, n,
           "a decimal number without a leading zero (YAML 1.1 reads " + t +
               " as octal; write it without the leading zero)");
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

  // yaml-cpp keeps both entries of a repeated key and node[key] returns the first, so a second
  // "zones:" would be ignored without a word. Every map in the document is checked here.
  void refuse_duplicate_keys(const YAML::Node& node, const std::string& prefix) const {
    if (node.IsSequence()) {
      for (std::size_t i = 0; i < node.size(); ++i)
        refuse_duplicate_keys(node[i], prefix + "[" + std::to_string(i) + "]");
      return;
    }
    if (!node.IsMap()) return;
    std::map<std::string, YAML::Mark> seen;
    for (const auto& kv : node) {
      const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : "?";
      const std::string name = prefix.empty() ? key : prefix + "." + key;
      const auto [it, fresh] = seen.emplace(key, kv.first.Mark());
      if (!fresh)
        throw FileError(file_, "duplicate key '" + name + "'" + line_of(kv.first) +
                                   " (first at line " + std::to_string(it->second.line + 1) +
                                   "); expected each key once");
      refuse_duplicate_keys(kv.second, name);
    }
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

void validate_in_file(const cv::Vec4d& plane, const std::string& field, const fs::path& file) {
  try {
    validate_floor_plane(plane, field);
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
  require_option(password.empty() || password_file.empty(), "outputs.mqtt.password",
                 "both password and password_file", "at most one of them");
  require_option(!username.empty() || (password.empty() && password_file.empty()),
                 "outputs.mqtt.username", "''", "a user name when a password is given");
  require_option(tls_cert_file.empty() == tls_key_file.empty(), "outputs.mqtt.tls.cert_file",
                 "'" + tls_cert_file + "' with key_file '" + tls_key_file + "'",
                 "both cert_file and key_file, or neither");
  require_option(tls_cert_file.empty() || !tls_ca_file.empty(), "outputs.mqtt.tls.ca_file", "''",
                 "a CA file when a client certificate is given");
  // Missing files are start-up errors here, not a broker that silently never connects later.
  auto readable = [](const std::string& f, const char* what) {
    if (f.empty()) return;
    std::ifstream in(f);
    if (!in) throw FileError(f, std::string("cannot read the MQTT ") + what);
  };
  readable(tls_ca_file, "TLS CA file (outputs.mqtt.tls.ca_file)");
  readable(tls_cert_file, "TLS client certificate (outputs.mqtt.tls.cert_file)");
  readable(tls_key_file, "TLS client key (outputs.mqtt.tls.key_file)");
  (void)resolved_password();  // throws for an unreadable or empty password file
}

std::string MqttOptions::resolved_password() const {
  if (password_file.empty()) return password;
  std::ifstream in(password_file);
  std::string line;
  if (!in || !std::getline(in, line))
    throw FileError(password_file,
                    "cannot read the MQTT password file (outputs.mqtt.password_file)");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line.empty())
    throw FileError(password_file,
                    "the MQTT password file's first line is empty (outputs.mqtt.password_file)");
  return line;
}

void ModbusOptions::validate() const {
  // Dotted decimal exactly as the server parses it (inet_pton: no leading zeros, no spaces).
  auto ipv4 = [](const std::string& text) {
    in_addr a{};
    return inet_pton(AF_INET, text.c_str(), &a) == 1;
  };
  require_option(ipv4(bind_address), "outputs.modbus.bind_address", "'" + bind_address + "'",
                 "an IPv4 address such as 127.0.0.1");
  // Modbus TCP has no authentication: beyond loopback anyone on the network can read the state
  // and write the reset coil, so that takes an explicit key.
  require_option(allow_remote || is_loopback_ipv4(bind_address), "outputs.modbus.bind_address",
                 "'" + bind_address + "'",
                 "a loopback address (127.x.x.x); to listen beyond this host, where anyone on "
                 "that network can read the safety state and write the reset coil, also set "
                 "outputs.modbus.allow_remote: true");
  require_option(port >= 0 && port <= 65535, "outputs.modbus.port", std::to_string(port),
                 "1 to 65535 (0: any free port)");
  require_option((unit_id >= 0 && unit_id <= 247) || unit_id == 255, "outputs.modbus.unit_id",
                 std::to_string(unit_id), "0 to 247, or 255");
  require_option(max_clients >= 1 && max_clients <= 32, "outputs.modbus.max_clients",
                 std::to_string(max_clients), "1 to 32");
  require_option(client_timeout_ms >= 10 && client_timeout_ms <= 60000,
                 "outputs.modbus.client_timeout_ms", std::to_string(client_timeout_ms),
                 "10 to 60000 ms");
  require_option(idle_timeout_s >= 1 && idle_timeout_s <= 86400, "outputs.modbus.idle_timeout_s",
                 std::to_string(idle_timeout_s), "1 to 86400 s");
  require_option(reset_client_address.empty() || ipv4(reset_client_address),
                 "outputs.modbus.reset_client_address", "'" + reset_client_address + "'",
                 "the PLC's IPv4 address such as 127.0.0.1 (absent: any client)");
  require_option(reset_max_press_ms >= 100 && reset_max_press_ms <= 600000,
                 "outputs.modbus.reset_max_press_ms", std::to_string(reset_max_press_ms),
                 "100 to 600000 ms");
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
  if (floor_plane) validate_floor_plane(*floor_plane, "floor_plane");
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

void validate_floor_plane(const cv::Vec4d& p, const std::string& field) {
  std::ostringstream value;
  value << "[" << p[0] << ", " << p[1] << ", " << p[2] << ", " << p[3] << "]";
  const double norm = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
  require_option(std::isfinite(norm) && std::isfinite(p[3]) && std::abs(norm - 1.0) < 1e-3, field,
                 value.str() + " (|n| = " + std::to_string(norm) + ")",
                 "[nx, ny, nz, d] with a unit normal");
  // The camera is at the origin, so its height above the plane is n.0 + d = d: d > 0 means n points
  // towards the camera (up). A flipped plane is the same set of points, but every height above it
  // changes sign: presence (points 0.25-2.4 m above the floor) finds nobody, the head search's
  // body test fails and box zones are mirrored. So it is refused, never flipped silently.
  std::ostringstream flipped;
  flipped << "[" << 0.0 - p[0] << ", " << 0.0 - p[1] << ", " << 0.0 - p[2] << ", " << 0.0 - p[3]
          << "]";  // 0.0 - 0.0 is +0: no "-0" in the message
  std::ostringstream below;
  below << 0.0 - p[3];
  require_option(p[3] > 0, field, value.str(),
                 "a normal pointing up, towards the camera: d > 0 is the camera's height above the "
                 "floor (this plane puts the camera " +
                     below.str() + " m below the floor; if the plane is right, write " +
                     flipped.str() + ")");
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
  r.refuse_duplicate_keys(root, "");
  r.only_keys(root, "",
              {"rig", "skin_model", "background", "hazard", "floor_plane", "zones", "hold_time_s",
               "restart_interlock", "allow_short_stop_zone", "faults", "tracking", "presence",
               "iso13855", "heads", "outputs"});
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

  if (root["allow_short_stop_zone"])
    c.allow_short_stop_zone = r.boolean(root["allow_short_stop_zone"], "allow_short_stop_zone");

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
        r.only_keys(
            m, "outputs.mqtt",
            {"host", "port", "topic_prefix", "qos", "client_id", "keepalive_s", "reconnect_min_s",
             "reconnect_max_s", "username", "password", "password_file", "tls"});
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
        if (m["username"]) mq.username = r.text(m["username"], "outputs.mqtt.username");
        if (m["password"]) mq.password = r.text(m["password"], "outputs.mqtt.password");
        if (m["password_file"])
          mq.password_file = r.path(m["password_file"], "outputs.mqtt.password_file").string();
        if (const YAML::Node t = m["tls"]) {
          r.only_keys(t, "outputs.mqtt.tls", {"ca_file", "cert_file", "key_file"});
          if (!t["ca_file"]) r.fail("outputs.mqtt.tls", t, "a map with ca_file (required)");
          mq.tls_ca_file = r.path(t["ca_file"], "outputs.mqtt.tls.ca_file").string();
          if (t["cert_file"])
            mq.tls_cert_file = r.path(t["cert_file"], "outputs.mqtt.tls.cert_file").string();
          if (t["key_file"])
            mq.tls_key_file = r.path(t["key_file"], "outputs.mqtt.tls.key_file").string();
        }
      }
      c.mqtt = mq;
    }
    if (const YAML::Node m = o["modbus"]) {
      ModbusOptions mb;
      if (!m.IsNull()) {
        r.only_keys(
            m, "outputs.modbus",
            {"bind_address", "allow_remote", "port", "unit_id", "max_clients", "client_timeout_ms",
             "idle_timeout_s", "reset_client_address", "reset_max_press_ms"});
        if (m["bind_address"])
          mb.bind_address = r.text(m["bind_address"], "outputs.modbus.bind_address");
        if (m["allow_remote"])
          mb.allow_remote = r.boolean(m["allow_remote"], "outputs.modbus.allow_remote");
        if (m["port"]) mb.port = r.integer(m["port"], "outputs.modbus.port");
        if (m["unit_id"]) mb.unit_id = r.integer(m["unit_id"], "outputs.modbus.unit_id");
        if (m["max_clients"])
          mb.max_clients = r.integer(m["max_clients"], "outputs.modbus.max_clients");
        if (m["client_timeout_ms"])
          mb.client_timeout_ms =
              r.integer(m["client_timeout_ms"], "outputs.modbus.client_timeout_ms");
        if (m["idle_timeout_s"])
          mb.idle_timeout_s = r.integer(m["idle_timeout_s"], "outputs.modbus.idle_timeout_s");
        if (m["reset_client_address"])
          mb.reset_client_address =
              r.text(m["reset_client_address"], "outputs.modbus.reset_client_address");
        if (m["reset_max_press_ms"])
          mb.reset_max_press_ms =
              r.integer(m["reset_max_press_ms"], "outputs.modbus.reset_max_press_ms");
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
  if (config.floor_plane) validate_in_file(*config.floor_plane, "floor_plane", config.file);
  // The rig's plane is checked even when the config overrides it: a flipped plane in the rig
  // means the rig file is wrong, and other programs (headloc locate) read it.
  if (rig_floor_plane) validate_in_file(*rig_floor_plane, "floor_plane", config.rig);
  if (config.floor_plane) return *config.floor_plane;
  if (rig_floor_plane) return *rig_floor_plane;
  throw Error(config.file.string() + ": no floor plane: the rig " + config.rig.string() +
              " has no floor_plane and the config gives none (floor_plane: [nx, ny, nz, d], "
              "left rectified frame, n up); distances to the hazard are measured on the floor");
}

}  // namespace headloc
