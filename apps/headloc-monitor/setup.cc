#include "setup.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <regex>
#include <set>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "commission.h"
#include "coverage_check.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/io/frame_source.h"
#include "headloc/monitor/iso13855.h"

namespace headloc {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

namespace {

constexpr std::size_t kMaxZones = 8;
constexpr std::size_t kMaxNameChars = 64;
constexpr double kMaxMetres = 100;
constexpr int kMaxJsonDepth = 6;
constexpr std::size_t kMaxFootprint = 400;  // footprint cells per person sent to the page

Json vec_json(const cv::Vec3d& v, int decimals = 4) {
  return Json::array(
      {round_to(v[0], decimals), round_to(v[1], decimals), round_to(v[2], decimals)});
}

std::string read_text(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw FileError(file, "cannot be read");
  return {std::istreambuf_iterator<char>(in), {}};
}

HttpAnswer json_answer(int status, const Json& j) {
  return {status, "application/json", json_text(j), ""};
}

HttpAnswer error_answer(int status, const std::string& message) {
  return json_answer(status, Json{{"error", message}});
}

// Parses strict JSON: a repeated key or nesting beyond kMaxJsonDepth is refused (nlohmann keeps
// the last of two equal keys without a word; a config must mean one thing).
nlohmann::json parse_strict(const std::string& body) {
  std::vector<std::set<std::string>> keys;
  const nlohmann::json::parser_callback_t check = [&](int depth,
                                                      nlohmann::json::parse_event_t event,
                                                      nlohmann::json& parsed) {
    using E = nlohmann::json::parse_event_t;
    if (depth > kMaxJsonDepth)
      throw Error("nested more than " + std::to_string(kMaxJsonDepth) + " levels deep");
    if (event == E::object_start) keys.emplace_back();
    if (event == E::object_end && !keys.empty()) keys.pop_back();
    if (event == E::key && !keys.empty() && !keys.back().insert(parsed.get<std::string>()).second)
      throw Error("the key '" + parsed.get<std::string>() + "' is given twice");
    return true;
  };
  try {
    return nlohmann::json::parse(body, check);
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("not valid JSON: ") + e.what());
  }
}

void only_keys(const nlohmann::json& j, const std::string& where,
               const std::set<std::string>& allowed) {
  for (const auto& item : j.items())
    if (!allowed.count(item.key())) {
      std::string list;
      for (const std::string& a : allowed) list += (list.empty() ? "" : ", ") + a;
      std::string message = where;
      message += ": unknown key '";
      message += item.key();
      message += "'; expected ";
      message += list;
      throw Error(message);
    }
}

double metres(const nlohmann::json& j, const std::string& where) {
  if (!j.is_number()) throw Error(where + " = " + j.dump() + ": expected a number of metres");
  const double v = j.get<double>();
  if (!std::isfinite(v) || std::abs(v) > kMaxMetres)
    throw Error(where + " = " + j.dump() + ": expected metres within +-100");
  return v;
}

cv::Vec2d range(const nlohmann::json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 2)
    throw Error(where + " = " + j.dump() + ": expected [min, max] in metres");
  return {metres(j[0], where + "[0]"), metres(j[1], where + "[1]")};
}

Zone parse_zone(const nlohmann::json& z, const std::string& where) {
  if (!z.is_object())
    throw Error(where + ": expected {name, kind, distance_m} or {name, kind, box}");
  only_keys(z, where, {"name", "kind", "distance_m", "box"});
  Zone zone;
  if (!z.contains("name") || !z["name"].is_string())
    throw Error(where + ".name: expected a string");
  zone.name = z["name"].get<std::string>();
  const bool control = std::any_of(zone.name.begin(), zone.name.end(), [](char c) {
    return static_cast<unsigned char>(c) < 0x20 || c == 0x7f;
  });
  if (zone.name.empty() || zone.name.size() > kMaxNameChars || control)
    throw Error(where + ".name: expected 1 to 64 characters without control characters");
  if (!z.contains("kind") || !z["kind"].is_string())
    throw Error(where + ".kind: expected warning, slow or stop");
  const std::string kind = z["kind"].get<std::string>();
  if (kind == "warning")
    zone.kind = ZoneKind::kWarning;
  else if (kind == "slow")
    zone.kind = ZoneKind::kSlow;
  else if (kind == "stop")
    zone.kind = ZoneKind::kStop;
  else
    throw Error(where + ".kind = \"" + kind.substr(0, 32) + "\": expected warning, slow or stop");
  if (z.contains("distance_m") == z.contains("box"))
    throw Error(where + ": expected exactly one of distance_m (a disc) and box");
  if (z.contains("distance_m")) {
    zone.distance_m = round_to(metres(z["distance_m"], where + ".distance_m"), 3);
    return zone;
  }
  const nlohmann::json& b = z["box"];
  if (!b.is_object() || !b.contains("x") || !b.contains("y"))
    throw Error(where + ".box: expected {x: [min, max], y: [min, max]} in metres");
  only_keys(b, where + ".box", {"x", "y"});
  const cv::Vec2d x = range(b["x"], where + ".box.x"), y = range(b["y"], where + ".box.y");
  zone.box = FloorBox{round_to(x[0], 3), round_to(x[1], 3), round_to(y[0], 3), round_to(y[1], 3)};
  return zone;
}

std::string number_text(double v) { return Json(round_to(v, 3)).dump(); }

std::string zone_line(const Zone& z) {
  std::string line =
      "  - {name: " + Json(z.name).dump() + ", kind: " + std::string(to_string(z.kind));
  if (z.box)
    line += ", box: {x: [" + number_text(z.box->x_min_m) + ", " + number_text(z.box->x_max_m) +
            "], y: [" + number_text(z.box->y_min_m) + ", " + number_text(z.box->y_max_m) + "]}}";
  else
    line += ", distance_m: " + number_text(z.distance_m) + "}";
  return line;
}

bool same_zone(const Zone& a, const Zone& b) {
  constexpr double kTol = 1e-9;
  if (a.name != b.name || a.kind != b.kind || a.box.has_value() != b.box.has_value()) return false;
  if (!a.box) return std::abs(a.distance_m - b.distance_m) < kTol;
  return std::abs(a.box->x_min_m - b.box->x_min_m) < kTol &&
         std::abs(a.box->x_max_m - b.box->x_max_m) < kTol &&
         std::abs(a.box->y_min_m - b.box->y_min_m) < kTol &&
         std::abs(a.box->y_max_m - b.box->y_max_m) < kTol;
}

const char* content_type_of(const fs::path& file) {
  const std::string ext = file.extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js") return "text/javascript; charset=utf-8";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".png") return "image/png";
  if (ext == ".svg") return "image/svg+xml";
  return nullptr;
}

// The page runs only its own files: no inline script, nothing from elsewhere, not in a frame.
constexpr const char* kPageHeaders =
    "Content-Security-Policy: default-src 'self'; img-src 'self' blob: data:; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'none'\r\n"
    "X-Frame-Options: DENY\r\nReferrer-Policy: no-referrer\r\n";

}  // namespace

// ---- Zones as JSON ----------------------------------------------------------------------------

Json zones_json(const std::vector<Zone>& zones) {
  Json list = Json::array();
  for (const Zone& z : zones) {
    Json j{{"name", z.name}, {"kind", std::string(to_string(z.kind))}};
    if (z.box)
      j["box"] = Json{{"x", {round_to(z.box->x_min_m, 3), round_to(z.box->x_max_m, 3)}},
                      {"y", {round_to(z.box->y_min_m, 3), round_to(z.box->y_max_m, 3)}}};
    else
      j["distance_m"] = round_to(z.distance_m, 3);
    list.push_back(std::move(j));
  }
  return list;
}

ZonesRequest parse_zones_request(const std::string& body) {
  const nlohmann::json j = parse_strict(body);
  if (!j.is_object()) throw Error("the body: expected an object {\"zones\": [...]}");
  only_keys(j, "the body", {"zones", "dry_run"});
  ZonesRequest r;
  if (j.contains("dry_run")) {
    if (!j["dry_run"].is_boolean()) throw Error("dry_run: expected true or false");
    r.dry_run = j["dry_run"].get<bool>();
  }
  if (!j.contains("zones") || !j["zones"].is_array() || j["zones"].empty() ||
      j["zones"].size() > kMaxZones)
    throw Error("zones: expected a list of 1 to 8 zones");
  for (std::size_t i = 0; i < j["zones"].size(); ++i)
    r.zones.push_back(parse_zone(j["zones"][i], "zones[" + std::to_string(i) + "]"));
  return r;
}

// ---- The config file ---------------------------------------------------------------------------

std::string replace_config_zones(const std::string& text, const std::vector<Zone>& zones,
                                 const std::string& comment) {
  std::string block = "zones:" + (comment.empty() ? "" : "  # " + comment) + "\n";
  for (const Zone& z : zones) block += zone_line(z) + "\n";
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  static const std::regex zones_key(R"(^zones\s*:.*$)");
  // Inside the block: indented lines, list items at the key's column, blank lines (kept only
  // when more of the block follows them).
  const auto in_block = [](const std::string& l) {
    return !l.empty() && (l[0] == ' ' || l[0] == '\t' || l[0] == '-');
  };
  const auto blank = [](const std::string& l) {
    return l.find_first_not_of(" \t\r") == std::string::npos;
  };
  std::string result;
  bool replaced = false;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (replaced || !std::regex_match(lines[i], zones_key)) {
      result += lines[i] + "\n";
      continue;
    }
    result += block;
    replaced = true;
    std::size_t j = i + 1;
    while (true) {
      std::size_t k = j;
      while (k < lines.size() && blank(lines[k])) ++k;
      if (k >= lines.size() || !in_block(lines[k])) break;
      j = k + 1;
    }
    i = j - 1;
  }
  if (!replaced) result += block;
  return result;
}

Json setup_coverage_json(const MonitorConfig& config, const CoverageMap& map) {
  const CoverageCheck check = check_coverage(map, config.zones, config.coverage);
  Json zones = Json::array();
  for (const ZoneCoverage& z : check.zones) {
    Json unseen = Json::array(), out = Json::array();
    for (std::size_t h = 0; h < map.heights_m.size(); ++h) {
      unseen.push_back(round_to(z.uncovered_share(static_cast<int>(h)), 4));
      out.push_back(
          round_to(z.cells > 0 ? static_cast<double>(z.out_of_view[h]) / z.cells : 0.0, 4));
    }
    zones.push_back(Json{{"name", z.name},
                         {"kind", std::string(to_string(z.kind))},
                         {"cells", z.cells},
                         {"uncovered_share", std::move(unseen)},
                         {"out_of_view_share", std::move(out)}});
  }
  return Json{{"height_m", config.coverage.check_height_m},
              {"max_uncovered_stop_share", config.coverage.max_uncovered_stop_share},
              {"warn_only", config.coverage.warn_only},
              {"occlusion_checked", map.occlusion_checked},
              {"passed", check.passed()},
              {"blind", check.blind},
              {"heights_m", map.heights_m},
              {"zones", std::move(zones)}};
}

ZonesWrite write_config_zones(const fs::path& config_file, const std::vector<Zone>& zones,
                              bool dry_run, const SetupCoverageInputs* coverage) {
  const std::string old_text = read_text(config_file);
  ZonesWrite w;
  try {
    w.previous = parse_monitor_config(old_text, config_file).zones;
  } catch (const Error&) {
    // A file that no longer parses (edited by hand meanwhile) gets its zones replaced all the
    // same: the new text must parse as a whole below.
  }
  const std::string text =
      replace_config_zones(old_text, zones, "written by the setup page (headloc-monitor --setup)");
  const auto check = [&](const MonitorConfig& c) {
    bool same = c.zones.size() == zones.size();
    for (std::size_t i = 0; same && i < zones.size(); ++i) same = same_zone(c.zones[i], zones[i]);
    if (!same)
      throw FileError(config_file, "the zones written did not read back (a second zones block?)");
    // The start-up's ISO 13855 check: a stop zone shorter than S is refused unless the config
    // allows it (then saved, and the page shows the warning).
    const StopZoneCheck s = enforce_stop_zone(c);
    w.stop_zone = s.stop_zone ? s.stop_zone->name : "";
    w.reach_m = s.reach_m;
    w.minimum_m = s.minimum_m;
    w.short_zone = s.short_zone;
    // The start-up's coverage check: refused (enforce_coverage throws, naming where the stop
    // zone is not seen) unless coverage.warn_only; then saved, and the page shows the warning.
    if (coverage) {
      const CoverageMap map =
          monitor_coverage(c, *coverage->rig, coverage->floor, coverage->background);
      enforce_coverage(c, map);
      w.coverage = setup_coverage_json(c, map);
    }
  };
  if (dry_run) {
    w.config = parse_monitor_config(text, config_file);
    check(w.config);
    return w;
  }
  w.config = write_config_text(config_file, text, check);
  w.written = true;
  return w;
}

// ---- The bird's-eye map -----------------------------------------------------------------------

FloorHeightMap floor_height_map(const BackgroundModel& background, const Rig& rig,
                                const FloorFrame& frame, double cell_m, double half_extent_m) {
  require_option(cell_m > 0.01 && cell_m <= 1, "cell_m", std::to_string(cell_m), "0.01 to 1 m");
  const double f = rig.focal_px(), base = rig.baseline_m();
  const cv::Point2d c = rig.principal_point();
  struct Sample {
    cv::Vec2d xy;
    double height;
  };
  std::vector<Sample> samples;
  const cv::Mat& d = background.disparity;
  const cv::Vec3d& n = frame.normal();
  const double plane_d = -n.dot(frame.origin_left());
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u) {
      const float disp = d.at<float>(v, u);
      if (!std::isfinite(disp) || disp <= 0) continue;
      const double z = f * base / static_cast<double>(disp);
      const cv::Vec3d p((u * background.stride - c.x) * z / f,
                        (v * background.stride - c.y) * z / f, z);
      const double h = n.dot(p) + plane_d;
      const cv::Vec2d xy = frame.to_floor(p);
      if (h > 3.0 || h < -0.5 || std::abs(xy[0]) > half_extent_m || std::abs(xy[1]) > half_extent_m)
        continue;
      samples.push_back({xy, h});
    }
  FloorHeightMap m;
  m.cell_m = cell_m;
  m.samples = static_cast<int>(samples.size());
  if (samples.empty()) return m;
  double x0 = samples[0].xy[0], x1 = x0, y0 = samples[0].xy[1], y1 = y0;
  for (const Sample& s : samples) {
    x0 = std::min(x0, s.xy[0]);
    x1 = std::max(x1, s.xy[0]);
    y0 = std::min(y0, s.xy[1]);
    y1 = std::max(y1, s.xy[1]);
  }
  m.x_min_m = std::floor(x0 / cell_m) * cell_m;
  m.y_min_m = std::floor(y0 / cell_m) * cell_m;
  m.cols = static_cast<int>(std::floor((x1 - m.x_min_m) / cell_m)) + 1;
  m.rows = static_cast<int>(std::floor((y1 - m.y_min_m) / cell_m)) + 1;
  m.height_m.assign(static_cast<std::size_t>(m.cols) * static_cast<std::size_t>(m.rows),
                    std::numeric_limits<float>::quiet_NaN());
  for (const Sample& s : samples) {
    const int col = std::clamp(static_cast<int>((s.xy[0] - m.x_min_m) / cell_m), 0, m.cols - 1);
    const int row = std::clamp(static_cast<int>((s.xy[1] - m.y_min_m) / cell_m), 0, m.rows - 1);
    float& cell = m.height_m[static_cast<std::size_t>(row) * static_cast<std::size_t>(m.cols) +
                             static_cast<std::size_t>(col)];
    if (std::isnan(cell) || s.height > static_cast<double>(cell))
      cell = static_cast<float>(s.height);
  }
  return m;
}

Json floor_height_map_json(const FloorHeightMap& m) {
  Json cells = Json::array();
  for (const float h : m.height_m)
    cells.push_back(std::isnan(h) ? Json(nullptr) : Json(static_cast<int>(std::lround(h * 100))));
  return Json{{"cell_m", m.cell_m},
              {"x_min_m", round_to(m.x_min_m, 3)},
              {"y_min_m", round_to(m.y_min_m, 3)},
              {"cols", m.cols},
              {"rows", m.rows},
              {"samples", m.samples},
              {"height_cm", std::move(cells)}};
}

// ---- The hazard from a click ------------------------------------------------------------------

ClickedPoint point_at_pixel(const cv::Mat& disparity, const Rig& rig, cv::Point2d pixel,
                            int half_window) {
  ClickedPoint r;
  if (disparity.empty() || disparity.type() != CV_32F) {
    r.refused = "no disparity yet (no frame processed)";
    return r;
  }
  // The disparity may be of another size than the image (a scaled pipeline): pixels scale.
  const double sx = static_cast<double>(disparity.cols) / rig.image_size.width;
  const double sy = static_cast<double>(disparity.rows) / rig.image_size.height;
  const int u = static_cast<int>(std::lround(pixel.x * sx)),
            v = static_cast<int>(std::lround(pixel.y * sy));
  if (!std::isfinite(pixel.x) || !std::isfinite(pixel.y) || u < 0 || v < 0 || u >= disparity.cols ||
      v >= disparity.rows) {
    r.refused = "the pixel is off the image";
    return r;
  }
  std::vector<float> values;
  for (int y = std::max(0, v - half_window); y <= std::min(disparity.rows - 1, v + half_window);
       ++y)
    for (int x = std::max(0, u - half_window); x <= std::min(disparity.cols - 1, u + half_window);
         ++x) {
      ++r.window;
      const float d = disparity.at<float>(y, x);
      if (std::isfinite(d) && d > 0) values.push_back(d);
    }
  r.valid = static_cast<int>(values.size());
  if (r.valid * 4 < r.window) {
    r.refused = "too little disparity around the pixel (" + std::to_string(r.valid) + " of " +
                std::to_string(r.window) + "): click on textured ground or the robot's base";
    return r;
  }
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  r.disparity_px = static_cast<double>(*mid) / sx;
  const double f = rig.focal_px(), z = f * rig.baseline_m() / r.disparity_px;
  const cv::Point2d c = rig.principal_point();
  r.p_left = {(pixel.x - c.x) * z / f, (pixel.y - c.y) * z / f, z};
  r.ok = true;
  return r;
}

// ---- What the run loop shows the page ---------------------------------------------------------

SetupState::SetupState(std::chrono::milliseconds min_interval)
    : min_interval_(min_interval),
      live_(json_text(Json{{"state", "FAULT"},
                           {"frame", ""},
                           {"frames", 0},
                           {"nearest_m", nullptr},
                           {"faults", Json::array()},
                           {"people", Json::array()},
                           {"separation", nullptr},
                           {"ended", nullptr}})) {}

void SetupState::offer_images(const cv::Mat& left_rectified, const cv::Mat& disparity) {
  const std::int64_t now = steady_now_ns();
  if (now < next_ns_ || left_rectified.empty()) return;
  next_ns_ = now + min_interval_.count();
  cv::Mat image = left_rectified.clone(), disp = disparity.clone();
  std::lock_guard<std::mutex> lock(mutex_);
  image_ = std::move(image);
  disparity_ = std::move(disp);
  ++image_seq_;
}

void SetupState::set_step(const MonitorStep& step) {
  const std::int64_t now = steady_now_ns();
  const int state = static_cast<int>(step.state);
  if (now < next_step_ns_ && state == last_state_) return;
  next_step_ns_ = now + min_interval_.count() / 2;
  last_state_ = state;
  Json people = Json::array();
  for (const PersonStatus& p : step.people) {
    Json footprint = Json::array();
    for (std::size_t i = 0; i < p.footprint_left.size() && i < kMaxFootprint; ++i)
      footprint.push_back(vec_json(p.footprint_left[i], 3));
    people.push_back(Json{{"id", p.track_id},
                          {"p_left", vec_json(p.p_left, 3)},
                          {"footprint_left", std::move(footprint)},
                          {"distance_m", round_to(p.distance_m, 3)},
                          {"from_head", p.from_head},
                          {"coasting", p.coasting},
                          {"zone", p.zone}});
  }
  Json j{{"state", std::string(to_string(step.state))},
         {"frame", step.frame},
         {"frames", step.index},
         {"nearest_m", json_of(step.nearest_m)},
         {"faults", json_of(step.faults)},
         {"people", std::move(people)},
         {"separation", step.separation ? json_of(*step.separation) : Json(nullptr)}};
  std::lock_guard<std::mutex> lock(mutex_);
  j["ended"] = ended_.empty() ? Json(nullptr) : Json(ended_);
  live_ = json_text(j);
}

void SetupState::set_ended(const std::string& reason) {
  std::lock_guard<std::mutex> lock(mutex_);
  ended_ = reason.empty() ? "ended" : reason;
  Json j = Json::parse(live_);
  j["ended"] = ended_;
  live_ = json_text(j);
}

std::string SetupState::live_json() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return live_;
}

std::shared_ptr<const std::vector<std::uint8_t>> SetupState::jpeg() {
  cv::Mat image;
  std::uint64_t seq = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (jpeg_ && jpeg_seq_ == image_seq_) return jpeg_;
    if (image_.empty()) return nullptr;
    image = image_;  // shared: offer_images replaces it, never writes into it
    seq = image_seq_;
  }
  auto bytes = std::make_shared<std::vector<std::uint8_t>>();
  cv::imencode(".jpg", image, *bytes, {cv::IMWRITE_JPEG_QUALITY, 85});
  std::lock_guard<std::mutex> lock(mutex_);
  if (seq >= jpeg_seq_) {
    jpeg_ = bytes;
    jpeg_seq_ = seq;
  }
  return bytes;
}

cv::Mat SetupState::disparity() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return disparity_;
}

PerceptionResult SetupPerception::process(const StereoFrame& frame, const SearchPlan& search) {
  PerceptionResult r = inner_.process(frame, search);
  state_.offer_images(r.left_rectified, r.disparity);
  return r;
}

// ---- The page's files and the token -----------------------------------------------------------

fs::path find_setup_files(const fs::path& given) {
  if (!given.empty()) {
    if (!fs::exists(given / "index.html"))
      throw FileError(given, "has no index.html (--setup-dir: the folder of the setup page)");
    return given;
  }
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  fs::path dir = exe.parent_path().parent_path() / "share" / "headloc" / "setup";
  if (ec || !fs::exists(dir / "index.html"))
    throw FileError(dir,
                    "has no setup page (index.html): give its folder with --setup-dir "
                    "(web/setup in the source tree)");
  return dir;
}

std::string random_write_token() {
  std::ifstream in("/dev/urandom", std::ios::binary);
  unsigned char bytes[16] = {};
  if (!in.read(reinterpret_cast<char*>(bytes), sizeof(bytes)))
    throw Error("/dev/urandom: cannot be read (the setup page's write token)");
  static const char* hex = "0123456789abcdef";
  std::string token;
  for (const unsigned char b : bytes) {
    token += hex[b >> 4];
    token += hex[b & 15];
  }
  return token;
}

// ---- The requests -----------------------------------------------------------------------------

SetupService::SetupService(SetupServiceOptions options, const MonitorConfig& running,
                           const Rig& rig, const cv::Vec4d& floor,
                           const std::optional<BackgroundModel>& background, SetupState& state)
    : options_(std::move(options)),
      running_(running),
      rig_(rig),
      floor_(floor),
      state_(state),
      background_(background) {
  for (const char* name : {"index.html", "setup.js", "setup.css"})
    if (!fs::exists(options_.files_dir / name))
      throw FileError(options_.files_dir / name, "is missing (the setup page's files)");
  for (const fs::directory_entry& e : fs::directory_iterator(options_.files_dir)) {
    const char* type = content_type_of(e.path());
    if (e.is_regular_file() && type)
      files_[e.path().filename().string()] = {type, read_text(e.path())};
  }
  Json map{{"available", false}, {"reason", "no background learned (--learn-background)"}};
  if (background) {
    const FloorHeightMap m =
        floor_height_map(*background, rig_, FloorFrame(floor_, running_.hazard_left));
    map = floor_height_map_json(m);
    map["available"] = m.samples > 0;
    if (m.samples == 0) map["reason"] = "the background has no depth near the hazard";
  }
  map_json_ = json_text(map);
  // The coverage map of the running hazard and zones, as --print-coverage and the start-up check
  // compute it (the same grid, cells and shares).
  Json cov;
  try {
    const CoverageMap m =
        monitor_coverage(running_, rig_, floor_, background_ ? &*background_ : nullptr);
    cov = coverage_json(m, running_.zones);
    cov["available"] = true;
    cov["hazard_left"] = vec_json(running_.hazard_left);
    cov["check"] = setup_coverage_json(running_, m);
    cov["note"] = m.occlusion_checked
                      ? "hidden parts from the learned background"
                      : "the cameras' view only, no background learned yet, so static objects "
                        "may hide more (--learn-background)";
  } catch (const Error& e) {
    cov = Json{{"available", false}, {"reason", e.what()}};
  }
  coverage_json_ = json_text(cov);
}

std::string SetupService::geometry_json() const {
  // The file as it is now (saved zones, a moved hazard); the running config when it does not
  // parse any more (then the error is shown).
  MonitorConfig file = running_;
  std::string file_error;
  try {
    file = read_monitor_config(options_.config_file);
  } catch (const Error& e) {
    file_error = e.what();
  }
  const FloorFrame frame(floor_, file.hazard_left);
  const Iso13855Result iso = iso13855_minimum_distance(file.iso13855);
  const cv::Matx34d& proj = rig_.P1;
  const cv::Vec2d camera = frame.to_floor(cv::Vec3d(0, 0, 0));
  Json j{{"config", options_.config_file.string()},
         {"image", {{"width", rig_.image_size.width}, {"height", rig_.image_size.height}}},
         {"K", {proj(0, 0), proj(1, 1), proj(0, 2), proj(1, 2)}},
         {"floor_plane", {floor_[0], floor_[1], floor_[2], floor_[3]}},
         {"frame",
          {{"origin", vec_json(frame.origin_left(), 5)},
           {"x", vec_json(frame.x_axis(), 6)},
           {"y", vec_json(frame.y_axis(), 6)},
           {"n", vec_json(frame.normal(), 6)}}},
         {"camera_xy", {round_to(camera[0], 3), round_to(camera[1], 3)}},
         {"hazard_left", vec_json(file.hazard_left)},
         {"running_hazard_left", vec_json(running_.hazard_left)},
         {"zones", zones_json(file.zones)},
         {"running_zones", zones_json(running_.zones)},
         {"file_error", file_error.empty() ? Json(nullptr) : Json(file_error)},
         {"iso13855",
          {{"s_m", round_to(iso.s_mm / 1000, 3)},
           {"t_s", round_to(iso.t_s, 3)},
           {"k_mm_s", iso.k_mm_s},
           {"c_mm", iso.c_mm},
           {"stop_time_ms", file.iso13855.machine_stop_time_ms},
           {"response_time_ms", file.iso13855.monitor_response_time_ms}}},
         {"allow_short_stop_zone", file.allow_short_stop_zone},
         {"person_margin_m", file.person_margin_m},
         {"applies", "at the next start: the running monitor keeps the config it started with"}};
  return json_text(j);
}

void SetupService::log_event(const std::string& event, const Json& fields) {
  if (options_.events_file.empty()) return;
  // A handle of its own, appending: each line is one write() of less than a buffer (the run
  // loop's handle appends whole lines the same way), so lines never mix.
  if (!events_) events_ = std::make_unique<EventLog>(options_.events_file);
  events_->log(0, event, fields);
}

HttpAnswer SetupService::post_zones(const HttpRequest& request) {
  ZonesRequest r;
  try {
    r = parse_zones_request(request.body);
  } catch (const Error& e) {
    return error_answer(400, e.what());
  }
  std::lock_guard<std::mutex> lock(write_mutex_);
  ZonesWrite w;
  SetupCoverageInputs coverage;
  coverage.rig = &rig_;
  coverage.floor = floor_;
  coverage.background = background_ ? &*background_ : nullptr;
  try {
    w = write_config_zones(options_.config_file, r.zones, r.dry_run, &coverage);
  } catch (const Error& e) {
    return error_answer(400, e.what());
  }
  const std::string backup = options_.config_file.string() + ".bak";
  if (w.written)
    log_event("zones_saved", Json{{"config", options_.config_file.string()},
                                  {"backup", backup},
                                  {"zones", zones_json(w.config.zones)},
                                  {"previous", zones_json(w.previous)},
                                  {"coverage_passed", w.coverage["passed"]},
                                  {"coverage_blind", w.coverage["blind"]},
                                  {"client", request.peer},
                                  {"applies", "at the next start"}});
  return json_answer(200, Json{{"written", w.written},
                               {"config", options_.config_file.string()},
                               {"backup", w.written ? Json(backup) : Json(nullptr)},
                               {"zones", zones_json(w.config.zones)},
                               {"stop_zone",
                                {{"name", w.stop_zone},
                                 {"reach_m", round_to(w.reach_m, 3)},
                                 {"minimum_m", round_to(w.minimum_m, 3)},
                                 {"short", w.short_zone}}},
                               {"coverage", w.coverage},
                               {"applies",
                                "at the next start: the running monitor keeps the zones it started "
                                "with until it is restarted"}});
}

HttpAnswer SetupService::post_hazard(const HttpRequest& request) {
  double u = 0, v = 0;
  bool dry_run = true;
  try {
    const nlohmann::json j = parse_strict(request.body);
    if (!j.is_object()) throw Error("the body: expected {\"u\": px, \"v\": px, \"dry_run\": ...}");
    only_keys(j, "the body", {"u", "v", "dry_run"});
    for (const char* k : {"u", "v"})
      if (!j.contains(k) || !j[k].is_number() || !std::isfinite(j[k].get<double>()))
        throw Error(std::string(k) + ": expected a pixel coordinate");
    u = j["u"].get<double>();
    v = j["v"].get<double>();
    if (j.contains("dry_run")) {
      if (!j["dry_run"].is_boolean()) throw Error("dry_run: expected true or false");
      dry_run = j["dry_run"].get<bool>();
    }
  } catch (const Error& e) {
    return error_answer(400, e.what());
  }
  const ClickedPoint p = point_at_pixel(state_.disparity(), rig_, {u, v});
  if (!p.ok) return error_answer(409, p.refused);
  const cv::Vec3d on_floor = FloorFrame(floor_, p.p_left).origin_left();
  Json answer{{"hazard_left", vec_json(p.p_left)},
              {"floor_left", vec_json(on_floor)},
              {"height_m", round_to(height_above_floor(p.p_left, floor_), 3)},
              {"disparity_px", round_to(p.disparity_px, 3)},
              {"valid", p.valid},
              {"window", p.window},
              {"written", false}};
  if (dry_run) return json_answer(200, answer);
  std::lock_guard<std::mutex> lock(write_mutex_);
  MonitorConfig before = running_;
  try {
    before = read_monitor_config(options_.config_file);
  } catch (const Error&) {
  }
  try {
    write_config_hazard(options_.config_file, p.p_left,
                        "setup page: pixel (" + fixed(u, 0) + ", " + fixed(v, 0) + "), disparity " +
                            fixed(p.disparity_px, 2) + " px (headloc-monitor --setup)");
  } catch (const Error& e) {
    return error_answer(400, e.what());
  }
  log_event("hazard_set", Json{{"config", options_.config_file.string()},
                               {"hazard", vec_json(p.p_left)},
                               {"previous", vec_json(before.hazard_left)},
                               {"pixel", {round_to(u, 1), round_to(v, 1)}},
                               {"disparity_px", round_to(p.disparity_px, 3)},
                               {"client", request.peer},
                               {"applies", "at the next start"}});
  answer["written"] = true;
  answer["backup"] = options_.config_file.string() + ".bak";
  answer["applies"] = "at the next start: the running monitor keeps its hazard until restarted";
  return json_answer(200, answer);
}

std::optional<HttpAnswer> SetupService::handle(const HttpRequest& request) {
  const std::string& path = request.path;
  if (path == "/setup")
    return HttpAnswer{301, "text/plain", "see /setup/\n", "Location: /setup/\r\n"};
  if (path.rfind("/setup/", 0) != 0) return std::nullopt;
  const std::string name = path.substr(7);
  if (request.method == "POST") {
    try {
      if (name == "zones") return post_zones(request);
      if (name == "hazard") return post_hazard(request);
    } catch (const std::exception& e) {  // an event log that cannot be written, say
      return error_answer(500, e.what());
    }
    return std::nullopt;
  }
  if (name == "geometry.json") return HttpAnswer{200, "application/json", geometry_json(), ""};
  if (name == "live.json") return HttpAnswer{200, "application/json", state_.live_json(), ""};
  if (name == "map.json") return HttpAnswer{200, "application/json", map_json_, ""};
  if (name == "coverage.json") return HttpAnswer{200, "application/json", coverage_json_, ""};
  if (name == "frame.jpg") {
    const auto jpeg = state_.jpeg();
    if (!jpeg) return HttpAnswer{503, "text/plain", "no frame yet\n", "Retry-After: 1\r\n"};
    return HttpAnswer{200, "image/jpeg", std::string(jpeg->begin(), jpeg->end()), ""};
  }
  const auto file = files_.find(name.empty() ? "index.html" : name);
  if (file == files_.end()) return std::nullopt;
  HttpAnswer a{200, file->second.first, file->second.second, kPageHeaders};
  // With a read token (--view-token) the page was opened as /setup/?token=T: its own files carry
  // the token too (setup.js adds it to every request it makes). Only a token's characters are
  // copied into the page.
  static const std::regex token_query(R"(^token=[A-Za-z0-9._~-]{1,256}$)");
  if (file->first == "index.html" && std::regex_match(request.query, token_query))
    for (const char* link : {"setup.css\"", "setup.js\""}) {
      const std::string from(link),
          to = from.substr(0, from.size() - 1) + "?" + request.query + "\"";
      if (const std::size_t at = a.body.find(from); at != std::string::npos)
        a.body.replace(at, from.size(), to);
    }
  return a;
}

}  // namespace headloc
