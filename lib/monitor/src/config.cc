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
#include <type_traits>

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
        std::string message = "unknown key '";
        if (!prefix.empty()) message += prefix + ".";
        message += key;
        message += "'";
        message += line_of(kv.first);
        message += "; expected one of: ";
        message += list;
        throw FileError(file_, message);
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
      std::string name = prefix;
      if (!name.empty()) name += '.';
      name += key;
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

// KEY.box: {x: [min, max], y: [min, max]} in the hazard's floor frame, metres, min < max.
FloorBox parse_floor_box(const Reader& r, const YAML::Node& b, const std::string& key) {
  r.only_keys(b, key + ".box", {"x", "y"});
  for (const char* k : {"x", "y"})
    if (!b[k])
      throw FileError(r.file(), key + ".box: missing key '" + k + "'" + r.line_of(b) +
                                    "; expected {x: [min, max], y: [min, max]} in metres");
  const cv::Vec2d x = r.vec<2>(b["x"], key + ".box.x");
  const cv::Vec2d y = r.vec<2>(b["y"], key + ".box.y");
  if (!(x[0] < x[1])) r.fail(key + ".box.x", b["x"], "[min, max] with min < max, metres");
  if (!(y[0] < y[1])) r.fail(key + ".box.y", b["y"], "[min, max] with min < max, metres");
  return FloorBox{x[0], x[1], y[0], y[1]};
}

// The parse of one zone (zones[i]): a disc or a box, with its own key checks.
Zone parse_zone(const Reader& r, const YAML::Node& z, const std::string& key) {
  r.only_keys(z, key, {"name", "kind", "distance_m", "box"});
  for (const char* k : {"name", "kind"})
    if (!z[k]) throw FileError(r.file(), key + ": missing key '" + k + "'" + r.line_of(z));
  if (!z["distance_m"] == !z["box"])
    throw FileError(
        r.file(),
        key +
            (z["box"] ? ": both 'distance_m' and 'box'" : ": missing key 'distance_m' (or 'box')") +
            r.line_of(z) + "; expected one of them: a disc (distance_m) or a box");
  Zone zone;
  zone.name = r.text(z["name"], key + ".name");
  zone.kind = parse_kind(r, z["kind"], key + ".kind");
  if (z["distance_m"]) {
    zone.distance_m = r.number(z["distance_m"], key + ".distance_m");
    if (zone.distance_m <= 0)
      r.fail(key + ".distance_m", z["distance_m"], "a positive distance in metres");
    return zone;
  }
  zone.box = parse_floor_box(r, z["box"], key);
  return zone;
}

void read_zones(const Reader& r, const YAML::Node& zones, const std::string& key,
                MonitorConfig& c) {
  if (!zones.IsSequence()) r.fail(key, zones, "a list of {name, kind, distance_m or box}");
  if (zones.size() == 0) r.fail(key, zones, "at least one zone");
  for (std::size_t i = 0; i < zones.size(); ++i)
    c.zones.push_back(parse_zone(r, zones[i], key + "[" + std::to_string(i) + "]"));
}

// The parse of one machine volume (machine_volumes[i]): {name, box: {x, y}, height_m: [lo, hi]}.
MachineVolume parse_machine_volume(const Reader& r, const YAML::Node& v, const std::string& key) {
  r.only_keys(v, key, {"name", "box", "height_m"});
  for (const char* k : {"name", "box", "height_m"})
    if (!v[k])
      throw FileError(r.file(), key + ": missing key '" + k + "'" + r.line_of(v) +
                                    "; expected {name, box: {x: [min, max], y: [min, max]}, "
                                    "height_m: [lo, hi]}");
  MachineVolume m;
  m.name = r.text(v["name"], key + ".name");
  if (m.name.empty()) r.fail(key + ".name", v["name"], "a name");
  m.box = parse_floor_box(r, v["box"], key);
  const cv::Vec2d h = r.vec<2>(v["height_m"], key + ".height_m");
  if (!(h[0] >= 0 && h[0] < h[1] && h[1] <= 5))
    r.fail(key + ".height_m", v["height_m"],
           "[lo, hi] metres above the floor with 0 <= lo < hi <= 5");
  m.height_lo_m = h[0];
  m.height_hi_m = h[1];
  return m;
}

void read_machine_volumes(const Reader& r, const YAML::Node& volumes, const std::string& key,
                          MonitorConfig& c) {
  if (!volumes.IsSequence())
    r.fail(key, volumes,
           "a list of {name, box: {x: [min, max], y: [min, max]}, height_m: [lo, hi]}");
  for (std::size_t i = 0; i < volumes.size(); ++i)
    c.machine_volumes.push_back(
        parse_machine_volume(r, volumes[i], key + "[" + std::to_string(i) + "]"));
}

// ---- The key table -------------------------------------------------------------------------
// Each key of the file is one line of kKeys below: its dotted name, the field it sets (a chain of
// member pointers, through std::optional sections, which a key's presence switches on), the
// values validate() accepts (as docs/monitor.md shows them; config_test checks the two agree),
// and what it means. The parser walks the table: the keys allowed in a map are the table's
// children of that map's name, so a key not in the table is an unknown key.

enum class KeyKind { kSection, kValue, kPathText, kZones, kList };
enum KeyFlags : unsigned { kOptional = 0, kRequired = 1, kMayBeEmpty = 2 };

struct KeySpec {
  const char* key;
  KeyKind kind;
  unsigned flags;
  const char* type;          // as the docs name it: number, integer, true/false, ...
  const char* range;         // values validate() accepts ("" = any value of the type)
  const char* default_text;  // nullptr: shown from a default MonitorConfig
  const char* doc;
  void (*read)(const Reader&, const YAML::Node&, const std::string&, MonitorConfig&);
  std::string (*show)(const MonitorConfig&);
};

template <typename T>
T& open(T& v) {
  return v;
}
template <typename T>
T& open(std::optional<T>& v) {
  if (!v) v.emplace();
  return *v;
}

// The field at the end of a member-pointer chain; every section on the way is opened, the leaf
// itself is returned as declared (std::optional leaves stay unset until read).
template <auto First, auto... Rest, typename Object>
auto& field(Object& o) {
  if constexpr (sizeof...(Rest) == 0)
    return o.*First;
  else
    return field<Rest...>(open(o.*First));
}

template <typename T>
struct Unoptional {
  using type = T;
};
template <typename T>
struct Unoptional<std::optional<T>> {
  using type = T;
};

template <typename T>
T read_value(const Reader& r, const YAML::Node& n, const std::string& key) {
  if constexpr (std::is_same_v<T, double>) return r.number(n, key);
  if constexpr (std::is_same_v<T, int>) return r.integer(n, key);
  if constexpr (std::is_same_v<T, bool>) return r.boolean(n, key);
  if constexpr (std::is_same_v<T, std::string>) return r.text(n, key);
  if constexpr (std::is_same_v<T, fs::path>) return r.path(n, key);
  if constexpr (std::is_same_v<T, cv::Vec3d>) return r.vec<3>(n, key);
  if constexpr (std::is_same_v<T, cv::Vec4d>) return r.vec<4>(n, key);
}

template <auto... Path>
void read_field(const Reader& r, const YAML::Node& n, const std::string& key, MonitorConfig& c) {
  auto& leaf = field<Path...>(c);
  leaf = read_value<typename Unoptional<std::remove_cvref_t<decltype(leaf)>>::type>(r, n, key);
}
// A file name kept as text (the MQTT options are plain strings): resolved like every path.
template <auto... Path>
void read_path_text(const Reader& r, const YAML::Node& n, const std::string& key,
                    MonitorConfig& c) {
  field<Path...>(c) = r.path(n, key).string();
}
template <auto... Path>
void open_section(const Reader&, const YAML::Node&, const std::string&, MonitorConfig& c) {
  open(field<Path...>(c));
}

template <typename T>
std::string show_value(const T& v) {
  std::ostringstream s;
  if constexpr (std::is_same_v<T, bool>) {
    s << (v ? "true" : "false");
  } else if constexpr (std::is_same_v<T, std::string> || std::is_same_v<T, fs::path>) {
    s << (v.empty() ? std::string("none") : fs::path(v).string());
  } else if constexpr (std::is_same_v<T, cv::Vec3d> || std::is_same_v<T, cv::Vec4d>) {
    for (int i = 0; i < T::channels; ++i) s << (i ? ", " : "[") << v[i];
    s << "]";
  } else {
    s << v;
  }
  return s.str();
}
template <typename T>
std::string show_value(const std::optional<T>& v) {
  return v ? show_value(*v) : "none";
}
template <auto... Path>
std::string show_field(const MonitorConfig& defaults) {
  MonitorConfig c = defaults;
  return show_value(field<Path...>(c));
}

template <auto... Path>
constexpr KeySpec value(const char* key, const char* type, const char* range, const char* doc,
                        unsigned flags = kOptional, const char* default_text = nullptr) {
  return {key,
          KeyKind::kValue,
          flags,
          type,
          range,
          default_text,
          doc,
          &read_field<Path...>,
          &show_field<Path...>};
}
template <auto... Path>
constexpr KeySpec path_text(const char* key, const char* doc, unsigned flags = kOptional) {
  return {key,
          KeyKind::kPathText,
          flags,
          "file",
          "",
          nullptr,
          doc,
          &read_path_text<Path...>,
          &show_field<Path...>};
}
constexpr KeySpec section(const char* key, const char* doc) {
  return {key, KeyKind::kSection, kOptional, "section", "a map", "", doc, nullptr, nullptr};
}
template <auto... Path>
constexpr KeySpec optional_section(const char* key, const char* doc) {
  return {key,
          KeyKind::kSection,
          kMayBeEmpty,
          "section",
          "a map (empty: the defaults)",
          "absent: off",
          doc,
          &open_section<Path...>,
          nullptr};
}

using C = MonitorConfig;
using F = FaultOptions;
using T = TrackerOptions;
using P = PresenceOptions;
using Q = MqttOptions;
using M = ModbusOptions;
using R = RigCheckOptions;
using L = LensCheckOptions;
using S = SeparationOptions;
using A = AttentionOptions;

// clang-format off
constexpr KeySpec kKeys[] = {
  value<&C::rig>("rig", "file", "", "the rig file (headloc-calibrate)", kRequired),
  value<&C::skin_model>("skin_model", "file", "", "the skin model (required to run; models/skin_workcell.yml for cells lit from above, models/skin_default.yml, or your own: docs/skin.md)"),
  value<&C::background>("background", "file", "", "the background file --learn-background writes", kOptional, "background.yml beside the config"),
  value<&C::hazard_left>("hazard", "[x, y, z]", "finite", "the hazard point, metres, left rectified frame", kRequired),
  value<&C::floor_plane>("floor_plane", "[nx, ny, nz, d]", "unit n, d > 0", "the floor, n up (towards the camera: d is the camera's height); overrides the rig's", kOptional, "the rig's"),
  {"zones", KeyKind::kZones, kRequired, "list", "at least one", "", "`{name, kind: warning, slow or stop, distance_m}` (a disc) or `{name, kind, box: {x: [min, max], y: [min, max]}}` (a box in the hazard's floor frame, above); at most one per kind; a stricter zone inside every less strict one (else \"overlaps\"); names unique", &read_zones, nullptr},
  {"machine_volumes", KeyKind::kList, kOptional, "list", "names unique; each inside some zone, its floor area at most the stop zone's; needs restart_interlock: true", "none", "cut-outs for the machine's own moving parts: `{name, box: {x: [min, max], y: [min, max]}, height_m: [lo, hi]}` in the hazard's floor frame (as a box zone); a foreground blob wholly inside one and not above its top is not a person, until a person touches it (then suspect until the operator's reset; \"Machine volumes\" above)", &read_machine_volumes, nullptr},
  value<&C::person_margin_m>("person_margin_m", "number", "[0, 2]", "every person counts this much nearer to every zone than measured (a foot, a hand, a carried box), metres"),
  value<&C::state_machine, &StateMachineOptions::hold_time_s>("hold_time_s", "number", "[0, 600]", "seconds a level must be clear before stepping down"),
  value<&C::state_machine, &StateMachineOptions::restart_interlock>("restart_interlock", "true/false", "", "leaving STOP/FAULT needs a manual reset"),
  value<&C::allow_short_stop_zone>("allow_short_stop_zone", "true/false", "", "run with a stop zone shorter than ISO 13855's S, with a warning and a `short_stop_zone` event (false: refused)"),
  section("coverage", "the start-up check of what the cameras see of the stop zone (coverage.h; docs/commissioning.md, \"The coverage map\")"),
  value<&C::coverage, &CoverageCheckOptions::max_uncovered_stop_share>("coverage.max_uncovered_stop_share", "number", "[0, 1]", "a stop zone with a larger share of its floor cells not seen by both cameras at 1.0 m above the floor is refused at start-up"),
  value<&C::coverage, &CoverageCheckOptions::warn_only>("coverage.warn_only", "true/false", "", "run with such a stop zone anyway, with a warning on stderr and a `coverage_blind` event (false: refused)"),
  section("faults", "camera and pipeline fault checks (FaultOptions; \"States\" below)"),
  value<&C::faults, &F::frame_deadline_ms>("faults.frame_deadline_ms", "number", "(0, 5000]", "a frame older than this, or no frame for this long, is a FAULT, ms"),
  value<&C::faults, &F::max_skew_ms>("faults.max_skew_ms", "number", ">= 0", "largest left/right capture time difference, ms"),
  value<&C::faults, &F::black_level>("faults.black_level", "number", "[0, 255]", "mean grey below this = black"),
  value<&C::faults, &F::saturated_level>("faults.saturated_level", "number", "[0, 255]", "grey at or above this counts as saturated"),
  value<&C::faults, &F::saturated_fraction>("faults.saturated_fraction", "number", "(0, 1]", "share of saturated pixels that means blinded"),
  value<&C::faults, &F::frozen_diff>("faults.frozen_diff", "number", ">= 0", "mean absolute difference to the previous frame below this = unchanged, grey levels"),
  value<&C::faults, &F::frozen_frames>("faults.frozen_frames", "integer", ">= 0", "unchanged frames in a row that mean frozen (0 = off)"),
  value<&C::faults, &F::min_disparity_coverage>("faults.min_disparity_coverage", "number", "[0, 1)", "share of measured disparities below this = collapsed"),
  value<&C::faults, &F::max_processing_ms>("faults.max_processing_ms", "number", "> 0", "one frame slower than this = overrun, ms"),
  value<&C::faults, &F::watchdog_ms>("faults.watchdog_ms", "number", "[frame_deadline_ms, 10000]", "pipeline silent this long = watchdog fault, ms"),
  value<&C::faults, &F::sample_stride>("faults.sample_stride", "integer", "[1, 64]", "pixel step of the image checks"),
  value<&C::faults, &F::repeated_rows_share>("faults.repeated_rows_share", "number", "[0, 1]", "bottom rows each equal to the row above, as a share of the height, from which a frame is corrupt (0 = off)"),
  value<&C::faults, &F::coverage_bands>("faults.coverage_bands", "integer", "[1, 64]", "horizontal bands of the per-band disparity coverage"),
  value<&C::faults, &F::min_band_coverage>("faults.min_band_coverage", "number", "[0, 1)", "the measured-disparity share in any band below this = collapsed (0 = off)"),
  section("faults.rig_check", "the moved-camera check (rig_moved; \"A moved camera\" below); the other RigCheckOptions keep their defaults"),
  value<&C::faults, &F::rig_check, &R::enabled>("faults.rig_check.enabled", "true/false", "", "false: no rig_moved check at all"),
  value<&C::faults, &F::rig_check, &R::feature_every>("faults.rig_check.feature_every", "integer", "[1, 3]", "the feature check runs on every Nth frame (N x 10 verdicts must fit in 30 frames)"),
  value<&C::faults, &F::rig_check, &R::max_vertical_px>("faults.rig_check.max_vertical_px", "number", "> 0", "fitted vertical misalignment at an image corner above this = suspect, px"),
  value<&C::faults, &F::rig_check, &R::max_offset_px>("faults.rig_check.max_offset_px", "number", "(0, 12)", "|disparity offset of the static cell against the background| above this = suspect, px"),
  value<&C::faults, &F::rig_check, &R::clear_frames>("faults.rig_check.clear_frames", "integer", "[1, 10000]", "clean frames in a row that clear a raised rig_moved"),
  section("faults.lens_check", "the partly-covered-lens check (lens_obstructed; \"A lens partly covered\" below); the other LensCheckOptions keep their defaults"),
  value<&C::faults, &F::lens_check, &L::enabled>("faults.lens_check.enabled", "true/false", "", "false: no lens_obstructed check at all"),
  value<&C::faults, &F::lens_check, &L::tile_px>("faults.lens_check.tile_px", "integer", "[16, 320]", "side of the tiles each camera is compared by, px"),
  value<&C::faults, &F::lens_check, &L::max_shift_px>("faults.lens_check.max_shift_px", "integer", "[0, 640]", "largest disparity between the cameras' views searched, px (a nearer person's tile may be judged against the wrong part)"),
  value<&C::faults, &F::lens_check, &L::texture_ratio>("faults.lens_check.texture_ratio", "number", "(0, 1)", "a tile with less than this share of the other camera's least texture at any shift is obstructed"),
  value<&C::faults, &F::lens_check, &L::dark_ratio>("faults.lens_check.dark_ratio", "number", "(0, 1)", "a tile with less than this share of the other camera's least grey at any shift is obstructed"),
  value<&C::faults, &F::lens_check, &L::min_share>("faults.lens_check.min_share", "number", "(0, 1]", "share of one camera's tiles obstructed that raises lens_obstructed"),
  value<&C::faults, &F::lens_check, &L::clear_frames>("faults.lens_check.clear_frames", "integer", "[1, 10000]", "frames in a row below min_share that clear a raised lens_obstructed"),
  section("tracking", "the head tracker and its search regions (TrackerOptions, RoiOptions)"),
  value<&C::tracking, &T::accel_noise>("tracking.accel_noise", "number", "(0, 100]", "white-acceleration std, m/s² per √s"),
  value<&C::tracking, &T::measurement_noise_m>("tracking.measurement_noise_m", "number", "(0, 10]", "position measurement std, metres"),
  value<&C::tracking, &T::initial_velocity_std>("tracking.initial_velocity_std", "number", "(0, 100]", "velocity std of a new track, m/s"),
  value<&C::tracking, &T::gate_m>("tracking.gate_m", "number", "> 0", "largest measurement-to-prediction distance matched, metres"),
  value<&C::tracking, &T::min_hits>("tracking.min_hits", "integer", ">= 1", "updates before a track is confirmed"),
  value<&C::tracking, &T::max_missed>("tracking.max_missed", "integer", ">= 0", "frames without a measurement before a track is deleted"),
  value<&C::tracking, &T::pose_accel_noise>("tracking.pose_accel_noise", "number", "(0, 100000]", "head pose filter (attention): white angular acceleration, deg/s² per √s"),
  value<&C::tracking, &T::pose_initial_rate_std>("tracking.pose_initial_rate_std", "number", "(0, 10000]", "head pose filter: angular rate std of a new pose, deg/s"),
  value<&C::tracking, &T::pose_within_deg>("tracking.pose_within_deg", "number", "(0, 90]", "head pose filter: the w of the estimator's confidence P(|error| < w), degrees (10 for PoseEstimator)"),
  value<&C::tracking, &T::pose_min_confidence>("tracking.pose_min_confidence", "number", "[0, 1)", "head pose filter: an angle estimated with less confidence is not used"),
  value<&C::tracking, &T::pose_max_unmeasured_s>("tracking.pose_max_unmeasured_s", "number", "> 0", "head pose filter: a track's pose is dropped (attention unknown) after this long without a measured one, s"),
  value<&C::roi, &RoiOptions::head_size_m>("tracking.head_size_m", "number", "(0, 1]", "head height used for the search region's size, metres"),
  value<&C::roi, &RoiOptions::margin>("tracking.roi_margin", "number", "[1, 10]", "extra scale on the search region's size"),
  value<&C::roi, &RoiOptions::full_search_every>("tracking.full_search_every", "integer", ">= 1", "full-frame search period, frames"),
  section("presence", "anything person-sized nearer than the learned background (PresenceOptions)"),
  value<&C::presence, &P::stride>("presence.stride", "integer", "[1, 32]", "sampling step, pixels"),
  value<&C::presence, &P::learn_frames>("presence.learn_frames", "integer", "[1, 10000]", "frames --learn-background averages"),
  value<&C::presence, &P::min_valid_share>("presence.min_valid_share", "number", "(0, 1]", "share of learning frames with a disparity for a known background"),
  value<&C::presence, &P::margin_px>("presence.margin_px", "number", "> 0", "disparity above the background that counts as nearer, pixels"),
  value<&C::presence, &P::min_height_m>("presence.min_height_m", "number", ">= 0", "lowest foreground point above the floor, metres"),
  value<&C::presence, &P::max_height_m>("presence.max_height_m", "number", "> min_height_m", "highest foreground point above the floor, metres"),
  value<&C::presence, &P::cell_m>("presence.cell_m", "number", "(0, 1]", "floor cell side, metres"),
  value<&C::presence, &P::min_points_per_cell>("presence.min_points_per_cell", "integer", ">= 1", "points that make a floor cell occupied"),
  value<&C::presence, &P::min_volume_m3>("presence.min_volume_m3", "number", ">= 0", "blob volume that means a person, m³ (0 = presence off)"),
  value<&C::presence, &P::nearest_rank>("presence.nearest_rank", "integer", "[1, 64]", "a blob's distance is that of its nearest_rank-th point nearest the hazard (1 = its nearest point; a blob of fewer points: its nearest)"),
  value<&C::presence, &P::measured_only>("presence.measured_only", "true/false", "", "learn the background from and find the foreground on measured disparities only, not interpolated ones (off: the sequences' figures; a real outdoor camera needs it, docs/monitor.md)"),
  section("heads", "the head search (docs/head.md step 9); unset keys keep headloc's defaults"),
  value<&C::heads, &HeadSettings::score_threshold>("heads.score_threshold", "number", "[-1, 1]", "score a head candidate of the skin-filtered search needs", kOptional, "0.34"),
  value<&C::heads, &HeadSettings::min_below_fill>("heads.min_below_fill", "number", "[0, 1]", "body test: measured share below the head (0 = off). Read by the hand-set cuts only: the monitor decides with the learned verifier (docs/head.md), where the below fill is one of its features", kOptional, "0.4"),
  value<&C::heads, &HeadSettings::max_level_share>("heads.max_level_share", "number", "[0, 1]", "level-surface test (1 = off, for cells where people work with their heads beside a machine top: docs/safety.md). Read by the hand-set cuts only, as `heads.min_below_fill`", kOptional, "0.012"),
  value<&C::heads, &HeadSettings::centre_front_window_m>("heads.centre_front_window_m", "number", "[0, 2]", "the head centre's second pass reads the head's front surface: pixels from the 10th percentile of the slice's depths to this far behind it, metres (0 = the whole 0.4 m slice; docs/head.md step 7). The shipped verifier was trained at 0.15", kOptional, "0.15"),
  section("iso13855", "the ISO 13855 minimum distance S the stop zone must reach (--print-iso13855)"),
  value<&C::iso13855, &Iso13855Options::machine_stop_time_ms>("iso13855.machine_stop_time_ms", "number", ">= 0", "robot stopping time after the stop signal, ms"),
  value<&C::iso13855, &Iso13855Options::monitor_response_time_ms>("iso13855.monitor_response_time_ms", "number", "> 0", "detection to output, ms (measure it: \"Measured\" below)"),
  value<&C::iso13855, &Iso13855Options::intrusion_distance_mm>("iso13855.intrusion_distance_mm", "number", ">= 0", "C: reach towards the hazard before detection, mm"),
  optional_section<&C::separation>("separation", "dynamic separation from the robot's speed (ISO/TS 15066; docs/safety.md): STOP nearer than S_p, SLOW within slow_margin_m beyond, combined with the fixed zones by the stricter; `separation: {}` = on with the defaults"),
  value<&C::separation, &S::enabled>("separation.enabled", "true/false", "", "false: the section is kept but off (the fixed zones alone)"),
  value<&C::separation, &S::min_person_speed_mps>("separation.min_person_speed_mps", "number", "[0, 5]", "v_h is the tracked speed towards the hazard, never below this, m/s (1.6: ISO/TS 15066's value for a speed not measured)"),
  value<&C::separation, &S::reaction_time_s>("separation.reaction_time_s", "number", "(0, 5], at least iso13855.monitor_response_time_ms", "T_r: the monitor's response time plus the robot controller's, s"),
  value<&C::separation, &S::stopping_time_s>("separation.stopping_time_s", "number", "[0, 5]", "T_s: the robot's stopping time from its maximum speed, s"),
  value<&C::separation, &S::stopping_distance_m>("separation.stopping_distance_m", "number", "[0, 5]", "s_max: the robot's stopping distance from its maximum speed (ISO 10218-1 annex B); S_s = s_max v_r / v_max, m"),
  value<&C::separation, &S::robot_max_speed_mps>("separation.robot_max_speed_mps", "number", "(0, 10]", "v_max: the robot's maximum speed, used whenever the PLC's speed is missing, stale or above it, m/s"),
  value<&C::separation, &S::intrusion_m>("separation.intrusion_m", "number", "[0, 2]", "C: intrusion distance (reach before detection), m"),
  value<&C::separation, &S::sensor_uncertainty_m>("separation.sensor_uncertainty_m", "number", "[0, 1]", "Z_d: the monitor's position uncertainty, m"),
  value<&C::separation, &S::robot_uncertainty_m>("separation.robot_uncertainty_m", "number", "[0, 1]", "Z_r: the robot's position uncertainty, m"),
  value<&C::separation, &S::slow_margin_m>("separation.slow_margin_m", "number", "[0, 10]", "SLOW within S_p + this, m"),
  value<&C::separation, &S::speed_timeout_s>("separation.speed_timeout_s", "number", "(0, 10]", "the PLC's robot heartbeat (Modbus register 11) must change within this, else v_max is used, s"),
  optional_section<&C::attention>("attention", "whether each person's head faces the hazard (head pose, attention.h; docs/monitor.md \"Attention\"): an aid, not a safety function (docs/safety.md)"),
  value<&C::attention, &A::pose_model>("attention.pose_model", "file", "", "the head pose model (headloc-train-pose; models/pose_default.yml.gz)", kRequired),
  value<&C::attention, &A::facing_limit_deg>("attention.facing_limit_deg", "number", "(0, 180)", "a person faces the hazard when the angle between the face direction and the line to the hazard is under this, degrees"),
  value<&C::attention, &A::max_sigma_deg>("attention.max_sigma_deg", "number", "(0, 180]", "attention is unknown when the smoothed yaw or pitch sd is above this, degrees"),
  value<&C::attention, &A::stricter_within_m>("attention.stricter_within_m", "number", "[0, 20]", "zone rule: a person nearer than this floor distance to the hazard (less person_margin_m) who does not face it (away or unknown) makes the demand stricter, metres (0 = off)"),
  value<&C::attention, &A::stricter_steps>("attention.stricter_steps", "integer", "[1, 3]", "zone rule: by this many levels (CLEAR, WARNING, SLOW, STOP; never beyond STOP)"),
  value<&C::attention, &A::pose_align>("attention.pose_align", "true/false", "", "the pose estimator's window alignment: a second look at the moved head window (more accurate, one more look per head: docs/pose.md, 'Speed'); false: one look"),
  section("outputs", "the network outputs; each is off unless its section is given"),
  optional_section<&C::mqtt>("outputs.mqtt", "MQTT publisher (see \"MQTT\" below); `mqtt: {}` = on with the defaults"),
  value<&C::mqtt, &Q::host>("outputs.mqtt.host", "text", "not empty", "broker host name or address"),
  value<&C::mqtt, &Q::port>("outputs.mqtt.port", "integer", "[1, 65535]", "broker port"),
  value<&C::mqtt, &Q::topic_prefix>("outputs.mqtt.topic_prefix", "text", "no + # and no leading or trailing /", "topics are <prefix>/state, /event, /online"),
  value<&C::mqtt, &Q::qos>("outputs.mqtt.qos", "integer", "[0, 2]", "MQTT quality of service"),
  value<&C::mqtt, &Q::client_id>("outputs.mqtt.client_id", "text", "", "MQTT client id", kOptional, "headloc-<topic_prefix>"),
  value<&C::mqtt, &Q::keepalive_s>("outputs.mqtt.keepalive_s", "integer", "[5, 3600]", "keep-alive, seconds"),
  value<&C::mqtt, &Q::reconnect_min_s>("outputs.mqtt.reconnect_min_s", "integer", "[1, reconnect_max_s]", "first reconnect delay, seconds"),
  value<&C::mqtt, &Q::reconnect_max_s>("outputs.mqtt.reconnect_max_s", "integer", "[1, 3600]", "largest reconnect delay (exponential backoff), seconds"),
  value<&C::mqtt, &Q::username>("outputs.mqtt.username", "text", "", "user name (needed with a password)"),
  value<&C::mqtt, &Q::password>("outputs.mqtt.password", "text", "", "password (better: password_file; at most one of the two)"),
  path_text<&C::mqtt, &Q::password_file>("outputs.mqtt.password_file", "a file whose first line is the password"),
  section("outputs.mqtt.tls", "TLS to the broker: on when given; the broker's certificate is always verified"),
  path_text<&C::mqtt, &Q::tls_ca_file>("outputs.mqtt.tls.ca_file", "CA certificate(s), PEM", kRequired),
  path_text<&C::mqtt, &Q::tls_cert_file>("outputs.mqtt.tls.cert_file", "client certificate, PEM (with key_file)"),
  path_text<&C::mqtt, &Q::tls_key_file>("outputs.mqtt.tls.key_file", "client private key, unencrypted PEM (with cert_file)"),
  optional_section<&C::modbus>("outputs.modbus", "Modbus TCP server for a PLC (see \"Modbus TCP\" below); `modbus: {}` = on with the defaults"),
  value<&C::modbus, &M::bind_address>("outputs.modbus.bind_address", "text", "an IPv4 address in 127.0.0.0/8 (any with allow_remote)", "the address to listen on"),
  value<&C::modbus, &M::allow_remote>("outputs.modbus.allow_remote", "true/false", "", "allow a bind_address beyond loopback (anyone on that network can read the state and write the reset coil)"),
  value<&C::modbus, &M::port>("outputs.modbus.port", "integer", "[0, 65535]", "TCP port (0 = any free port; 502 needs CAP_NET_BIND_SERVICE)"),
  value<&C::modbus, &M::unit_id>("outputs.modbus.unit_id", "integer", "[0, 247] or 255", "the only Modbus unit id answered"),
  value<&C::modbus, &M::max_clients>("outputs.modbus.max_clients", "integer", "[1, 32]", "simultaneous TCP clients"),
  value<&C::modbus, &M::client_timeout_ms>("outputs.modbus.client_timeout_ms", "integer", "[10, 60000]", "a request must be complete this long after its first byte, ms"),
  value<&C::modbus, &M::idle_timeout_s>("outputs.modbus.idle_timeout_s", "integer", "[1, 86400]", "a client without a complete request for this long is dropped, seconds"),
  value<&C::modbus, &M::reset_client_address>("outputs.modbus.reset_client_address", "text", "an IPv4 address", "the only client that may write (the reset and relearn coils, the robot speed and heartbeat registers)", kOptional, "any client"),
  value<&C::modbus, &M::reset_max_press_ms>("outputs.modbus.reset_max_press_ms", "integer", "[100, 600000]", "a reset press held longer than this resets nothing (a stuck button), ms"),
};
// clang-format on

std::string parent_of(const std::string& key) {
  const auto dot = key.rfind('.');
  return dot == std::string::npos ? "" : key.substr(0, dot);
}
std::string leaf_of(const std::string& key) {
  const auto dot = key.rfind('.');
  return dot == std::string::npos ? key : key.substr(dot + 1);
}

// Reads the map at `prefix` ("" = the top level) and, recursively, its sections.
void read_section(const Reader& r, const YAML::Node& map, const std::string& prefix,
                  MonitorConfig& c) {
  std::set<std::string> allowed;
  for (const KeySpec& k : kKeys)
    if (parent_of(k.key) == prefix) allowed.insert(leaf_of(k.key));
  r.only_keys(map, prefix, allowed);
  for (const KeySpec& k : kKeys) {
    if (parent_of(k.key) != prefix) continue;
    const std::string name = leaf_of(k.key);
    const YAML::Node n = map[name];
    if (!n) {
      if (k.flags & kRequired) {
        std::string message = prefix.empty() ? "" : prefix + ": ";
        message += "missing key '";
        message += name;
        message += "'";
        if (!prefix.empty()) message += r.line_of(map);
        throw FileError(r.file(), message);
      }
      continue;
    }
    if (k.read) k.read(r, n, k.key, c);
    if (k.kind == KeyKind::kSection && !(n.IsNull() && (k.flags & kMayBeEmpty)))
      read_section(r, n, k.key, c);
  }
}

}  // namespace

std::vector<MonitorConfigKey> monitor_config_keys() {
  MonitorConfig defaults;
  defaults.mqtt.emplace();
  defaults.modbus.emplace();
  defaults.separation.emplace();
  defaults.attention.emplace();
  std::vector<MonitorConfigKey> keys;
  for (const KeySpec& k : kKeys)
    keys.push_back({k.key, k.type, k.range,
                    k.default_text ? k.default_text
                    : k.show       ? k.show(defaults)
                                   : "",
                    k.doc, (k.flags & kRequired) != 0});
  return keys;
}

std::string monitor_config_keys_markdown() {
  std::string text = "| key | type | accepted | default | meaning |\n|---|---|---|---|---|\n";
  for (const MonitorConfigKey& k : monitor_config_keys())
    text += "| `" + k.key + "` | " + k.type + " | " + (k.range.empty() ? "any" : k.range) + " | " +
            (k.required ? "required" : k.default_value) + " | " + k.doc + " |\n";
  return text;
}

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
  if (centre_front_window_m)
    require_option(*centre_front_window_m >= 0 && *centre_front_window_m <= 2,
                   "heads.centre_front_window_m", std::to_string(*centre_front_window_m), "0..2");
}

void MonitorConfig::validate() const {
  for (int i = 0; i < 3; ++i)
    require_option(std::isfinite(hazard_left[i]), "hazard", std::to_string(hazard_left[i]),
                   "finite metres");
  if (floor_plane) validate_floor_plane(*floor_plane, "floor_plane");
  validate_zones(zones);
  validate_machine_volumes(machine_volumes, zones, state_machine.restart_interlock);
  require_option(person_margin_m >= 0 && person_margin_m <= 2, "person_margin_m",
                 std::to_string(person_margin_m), "[0, 2] metres");
  state_machine.validate();
  faults.validate();
  tracking.validate();
  roi.validate();
  presence.validate();
  iso13855.validate();
  coverage.validate();
  heads.validate();
  if (separation) {
    separation->validate();
    // T_r is the whole reaction: the monitor's own response time is part of it.
    require_option(separation->reaction_time_s >= iso13855.monitor_response_time_ms / 1000.0,
                   "separation.reaction_time_s", std::to_string(separation->reaction_time_s),
                   "at least iso13855.monitor_response_time_ms (" +
                       std::to_string(iso13855.monitor_response_time_ms / 1000.0) +
                       " s): T_r includes the monitor's response time");
  }
  if (attention) attention->validate();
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
  MonitorConfig c;
  c.file = file;
  c.background = file.parent_path() / "background.yml";
  read_section(r, root, "", c);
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
