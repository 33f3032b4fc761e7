// The setup page's server side (apps/headloc-monitor/setup.h; the page itself is tested in a real
// browser by setup_browser_test.py): the zones' JSON parser on well-formed and malformed bodies,
// the config's zones block rewritten (every other line kept) and written only when it starts
// (start-up validation, the ISO 13855 check, CONFIG.bak, atomic), the bird's-eye height map and
// the clicked point on a cell whose geometry is known exactly, the requests as the server
// hands them over (files, JSON, writes with their events), and the coverage map: coverage.json
// read back against compute_coverage, and the start-up's coverage check on every save.
#include "setup.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "coverage_check.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/iso13855.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "text: " << (text)

constexpr double kHeightTol = 1e-6;

std::string read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

std::string error_of(const std::string& body) {
  try {
    parse_zones_request(body);
  } catch (const Error& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(SetupZonesJson, ReadsDiscsAndBoxesRoundedToTheMillimetre) {
  const ZonesRequest r = parse_zones_request(
      R"({"zones": [{"name": "approach", "kind": "warning", "distance_m": 2.60004},
                    {"name": "danger zone", "kind": "stop",
                     "box": {"x": [-1, 1.25], "y": [-0.5, 0.9]}}], "dry_run": true})");
  ASSERT_EQ(r.zones.size(), 2u);
  EXPECT_TRUE(r.dry_run);
  EXPECT_EQ(r.zones[0].name, "approach");
  EXPECT_EQ(r.zones[0].kind, ZoneKind::kWarning);
  EXPECT_DOUBLE_EQ(r.zones[0].distance_m, 2.6);
  ASSERT_TRUE(r.zones[1].box);
  EXPECT_EQ(r.zones[1].kind, ZoneKind::kStop);
  EXPECT_DOUBLE_EQ(r.zones[1].box->x_max_m, 1.25);
  EXPECT_DOUBLE_EQ(r.zones[1].box->y_min_m, -0.5);
  // Written back as the page reads it.
  EXPECT_EQ(zones_json(r.zones).dump(),
            R"([{"name":"approach","kind":"warning","distance_m":2.6},)"
            R"({"name":"danger zone","kind":"stop","box":{"x":[-1.0,1.25],"y":[-0.5,0.9]}}])");
  EXPECT_FALSE(parse_zones_request(R"({"zones": [{"name": "a", "kind": "stop", "distance_m": 2}]})")
                   .dry_run);
}

TEST(SetupZonesJson, RefusesMalformedBodiesNamingWhatIsWrong) {
  const std::string disc = R"({"name": "a", "kind": "stop", "distance_m": 2})";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"", "not valid JSON"},
      {"{not json", "not valid JSON"},
      {R"({"zones": [)" + disc + "]", "not valid JSON"},
      {R"({"zones": [)" + disc + "]} trailing", "not valid JSON"},
      {"{\"zones\": [{\"name\": \"\xff\xfe\", \"kind\": \"stop\", \"distance_m\": 2}]}",
       "not valid JSON"},
      {R"([1, 2])", "expected an object"},
      {R"({"zones": [)" + disc + R"(], "zones": []})", "the key 'zones' is given twice"},
      {R"({"zones": [{"name": "a", "name": "b", "kind": "stop", "distance_m": 2}]})",
       "the key 'name' is given twice"},
      {R"({"zones": [[[[[[[[1]]]]]]]]})", "nested more than 6 levels"},
      {R"({"zones": [)" + disc + R"(], "extra": 1})", "unknown key 'extra'"},
      {R"({"zones": [)" + disc + R"(], "dry_run": "yes"})", "dry_run: expected true or false"},
      {R"({"zones": []})", "zones: expected a list of 1 to 8 zones"},
      {R"({"zones": {}})", "zones: expected a list"},
      {R"({})", "zones: expected a list"},
      {R"({"zones": [1]})", "zones[0]: expected {name, kind"},
      {R"({"zones": [{"kind": "stop", "distance_m": 2}]})", "zones[0].name: expected a string"},
      {R"({"zones": [{"name": 7, "kind": "stop", "distance_m": 2}]})", "zones[0].name"},
      {R"({"zones": [{"name": "", "kind": "stop", "distance_m": 2}]})", "1 to 64 characters"},
      {R"({"zones": [{"name": "a\u0001", "kind": "stop", "distance_m": 2}]})",
       "without control characters"},
      {R"({"zones": [{"name": ")" + std::string(65, 'n') + R"(", "kind": "stop",
          "distance_m": 2}]})",
       "1 to 64 characters"},
      {R"({"zones": [{"name": "a", "kind": "danger", "distance_m": 2}]})",
       "zones[0].kind = \"danger\": expected warning, slow or stop"},
      {R"({"zones": [{"name": "a", "distance_m": 2}]})", "zones[0].kind"},
      {R"({"zones": [{"name": "a", "kind": "stop"}]})", "exactly one of distance_m"},
      {R"({"zones": [{"name": "a", "kind": "stop", "distance_m": 2, "box": {}}]})",
       "exactly one of distance_m"},
      {R"({"zones": [{"name": "a", "kind": "stop", "distance_m": "2"}]})",
       "zones[0].distance_m = \"2\": expected a number"},
      {R"({"zones": [{"name": "a", "kind": "stop", "distance_m": 1e400}]})", "not valid JSON"},
      {R"({"zones": [{"name": "a", "kind": "stop", "distance_m": 1e5}]})", "within +-100"},
      {R"({"zones": [{"name": "a", "kind": "stop", "radius": 2}]})", "unknown key 'radius'"},
      {R"({"zones": [{"name": "a", "kind": "stop", "box": {"x": [0, 1]}}]})",
       "zones[0].box: expected {x: [min, max], y: [min, max]}"},
      {R"({"zones": [{"name": "a", "kind": "stop", "box": {"x": [0, 1], "y": [0]}}]})",
       "zones[0].box.y = [0]: expected [min, max]"},
      {R"({"zones": [{"name": "a", "kind": "stop", "box": {"x": [0, 1], "y": [0, null]}}]})",
       "zones[0].box.y[1] = null"},
      {R"({"zones": [{"name": "a", "kind": "stop", "box": {"x": [0, 1], "y": [0, 1], "z": 1}}]})",
       "unknown key 'z'"},
  };
  for (const auto& [body, message] : cases) EXPECT_CONTAINS(error_of(body), message) << body;
  std::string nine = R"({"zones": [)";
  for (int i = 0; i < 9; ++i) nine += (i ? ", " : "") + disc;
  EXPECT_CONTAINS(error_of(nine + "]}"), "1 to 8 zones");
}

// Mutated bodies (bytes flipped, dropped, duplicated; fixed seed): each is either a valid request
// or refused with Error, never anything else (a crash, another exception, a hang).
TEST(SetupZonesJson, MutatedBodiesAreParsedOrRefusedWithAnError) {
  const std::string valid =
      R"({"zones": [{"name": "approach", "kind": "warning", "distance_m": 2.6},)"
      R"( {"name": "danger", "kind": "stop", "box": {"x": [-1, 1], "y": [-0.5, 0.9]}}],)"
      R"( "dry_run": true})";
  cv::RNG rng(1234);
  int parsed = 0, refused = 0;
  for (int i = 0; i < 3000; ++i) {
    std::string body = valid;
    const int edits = 1 + rng.uniform(0, 4);
    for (int e = 0; e < edits && !body.empty(); ++e) {
      const auto at = static_cast<std::size_t>(rng.uniform(0, static_cast<int>(body.size())));
      switch (rng.uniform(0, 3)) {
        case 0:
          body[at] = static_cast<char>(rng.uniform(0, 256));
          break;
        case 1:
          body.erase(at, 1);
          break;
        default:
          body.insert(at, body.substr(at, static_cast<std::size_t>(rng.uniform(1, 12))));
      }
    }
    try {
      const ZonesRequest r = parse_zones_request(body);
      EXPECT_GE(r.zones.size(), 1u);
      ++parsed;
    } catch (const Error&) {
      ++refused;
    }
  }
  EXPECT_EQ(parsed + refused, 3000);
  EXPECT_GT(refused, 2000);  // most mutations break it
}

constexpr const char* kConfigText =
    "# the cell\n"
    "rig: rig.yml\n"
    "hazard: [0, 0, 3]  # the robot base\n"
    "zones:   # typed by hand\n"
    "  # the warning zone first\n"
    "  - {name: approach, kind: warning, distance_m: 2.6}\n"
    "\n"
    "  - {name: danger, kind: stop, distance_m: 1.6}\n"
    "\n"
    "# after the zones\n"
    "hold_time_s: 0.5\n";

TEST(SetupConfig, TheZonesBlockIsReplacedAndEveryOtherLineKept) {
  const std::vector<Zone> zones = {
      {"approach", ZoneKind::kWarning, 3.3},
      {"danger \"x\"", ZoneKind::kStop, 0, FloorBox{-1.27, 1.53, -1.4, 1.4}}};
  const std::string text = replace_config_zones(kConfigText, zones, "by the page");
  EXPECT_EQ(
      text,
      "# the cell\n"
      "rig: rig.yml\n"
      "hazard: [0, 0, 3]  # the robot base\n"
      "zones:  # by the page\n"
      "  - {name: \"approach\", kind: warning, distance_m: 3.3}\n"
      "  - {name: \"danger \\\"x\\\"\", kind: stop, box: {x: [-1.27, 1.53], y: [-1.4, 1.4]}}\n"
      "\n"
      "# after the zones\n"
      "hold_time_s: 0.5\n");
  const MonitorConfig c = parse_monitor_config(text, "cell.yml");
  ASSERT_EQ(c.zones.size(), 2u);
  EXPECT_EQ(c.zones[1].name, "danger \"x\"");
  EXPECT_DOUBLE_EQ(c.zones[1].box->x_min_m, -1.27);
  EXPECT_DOUBLE_EQ(c.state_machine.hold_time_s, 0.5);
  // A flow list over two lines, list items at the key's column, and no zones key at all.
  EXPECT_EQ(replace_config_zones("zones: [{name: a, kind: stop,\n  distance_m: 2}]\nrig: r\n",
                                 {zones[0]}, ""),
            "zones:\n  - {name: \"approach\", kind: warning, distance_m: 3.3}\nrig: r\n");
  EXPECT_EQ(replace_config_zones("zones:\n- {name: a}\n- {name: b}\nrig: r\n", {zones[0]}, ""),
            "zones:\n  - {name: \"approach\", kind: warning, distance_m: 3.3}\nrig: r\n");
  EXPECT_EQ(replace_config_zones("rig: r\n", {zones[0]}, ""),
            "rig: r\nzones:\n  - {name: \"approach\", kind: warning, distance_m: 3.3}\n");
  // "zones_extra:" is another key.
  EXPECT_EQ(replace_config_zones("zones_x: 1\n", {zones[0]}, ""),
            "zones_x: 1\nzones:\n  - {name: \"approach\", kind: warning, distance_m: 3.3}\n");
}

struct TempCell {
  fs::path dir, config;
  explicit TempCell(const std::string& extra = "") {
    dir = fs::temp_directory_path() /
          ("headloc_setup_" + std::to_string(::getpid()) + "_" + std::to_string(counter()++));
    fs::remove_all(dir);
    fs::create_directories(dir);
    config = dir / "cell.yml";
    std::ofstream(config) << kConfigText << extra;
  }
  ~TempCell() { fs::remove_all(dir); }
  static int& counter() {
    static int n = 0;
    return n;
  }
};

TEST(SetupConfig, ZonesAreWrittenOnlyWhenTheConfigWouldStart) {
  TempCell cell;
  const std::string before = read(cell.config);
  const std::vector<Zone> good = {{"approach", ZoneKind::kWarning, 3.0},
                                  {"danger", ZoneKind::kStop, 1.7}};
  // A dry run checks and writes nothing.
  ZonesWrite dry = write_config_zones(cell.config, good, true, nullptr);
  EXPECT_FALSE(dry.written);
  EXPECT_EQ(read(cell.config), before);
  EXPECT_FALSE(fs::exists(cell.dir / "cell.yml.bak"));
  EXPECT_EQ(dry.stop_zone, "danger");
  EXPECT_NEAR(dry.minimum_m, 1.522, 1e-9);
  // Refused: a stop zone outside the warning zone, a stop zone shorter than ISO 13855's S, no
  // stop zone, two of a kind. The file and its backup stay as they were.
  const std::vector<std::pair<std::vector<Zone>, std::string>> refused = {
      {{{"approach", ZoneKind::kWarning, 1.7}, {"danger", ZoneKind::kStop, 2.0}}, "overlaps"},
      {{{"approach", ZoneKind::kWarning, 3.0}, {"danger", ZoneKind::kStop, 1.2}}, "ISO 13855"},
      {{{"approach", ZoneKind::kWarning, 3.0}}, "no stop zone"},
      {{{"a", ZoneKind::kStop, 2.0}, {"b", ZoneKind::kStop, 1.8}}, "stop"},
  };
  for (const auto& [zones, message] : refused) {
    try {
      write_config_zones(cell.config, zones, false, nullptr);
      ADD_FAILURE() << "accepted: " << message;
    } catch (const Error& e) {
      EXPECT_CONTAINS(std::string(e.what()), message);
    }
    EXPECT_EQ(read(cell.config), before);
    EXPECT_FALSE(fs::exists(cell.dir / "cell.yml.bak"));
  }
  // Written: the new zones read back, the previous file kept as .bak.
  const ZonesWrite w = write_config_zones(cell.config, good, false, nullptr);
  EXPECT_TRUE(w.written);
  EXPECT_EQ(read(cell.dir / "cell.yml.bak"), before);
  ASSERT_EQ(w.previous.size(), 2u);
  EXPECT_DOUBLE_EQ(w.previous[0].distance_m, 2.6);
  const MonitorConfig back = read_monitor_config(cell.config);
  ASSERT_EQ(back.zones.size(), 2u);
  EXPECT_DOUBLE_EQ(back.zones[0].distance_m, 3.0);
  EXPECT_DOUBLE_EQ(back.zones[1].distance_m, 1.7);
  EXPECT_CONTAINS(read(cell.config), "hold_time_s: 0.5\n");
  // With allow_short_stop_zone a short zone is saved, flagged.
  TempCell allowed("allow_short_stop_zone: true\n");
  const ZonesWrite s = write_config_zones(
      allowed.config, {{"approach", ZoneKind::kWarning, 3.0}, {"danger", ZoneKind::kStop, 1.2}},
      false, nullptr);
  EXPECT_TRUE(s.short_zone);
}

// The test cell of the run-loop tests: 64x48, f 60 px, B 0.1 m, the floor 1.5 m under a level
// camera, the hazard 3 m ahead. A floor pixel (u, v) below the horizon (v > 24) is at depth
// z = f 1.5 / (v - 24) (disparity B (v - 24) / 1.5), and at floor point x = (u - 32) z / f,
// y = z - 3 of the hazard's floor frame.
Rig level_rig() { return make_rectified_rig({64, 48}, 60, {32, 24}, 0.1); }
const cv::Vec4d kFloor(0, -1, 0, 1.5);
const cv::Vec3d kHazard(0, 0, 3);

BackgroundModel floor_and_wall() {
  BackgroundModel b;
  b.image_size = {64, 48};
  b.stride = 1;
  b.frames = 1;
  b.disparity = cv::Mat(48, 64, CV_32F, cv::Scalar(std::numeric_limits<double>::infinity()));
  for (int v = 25; v < 48; ++v)
    for (int u = 0; u < 64; ++u)
      b.disparity.at<float>(v, u) = static_cast<float>(0.1 * (v - 24) / 1.5);
  // A wall 3 m ahead (disparity 2 px), rows 5..20, columns 28..36: 0.2 m either side of the
  // hazard, its top (row 5) 1.5 + (24 - 5) * 3 / 60 = 2.45 m above the floor.
  for (int v = 5; v <= 20; ++v)
    for (int u = 28; u <= 36; ++u) b.disparity.at<float>(v, u) = 2.0f;
  return b;
}

TEST(SetupMap, TheBackgroundSeenFromAboveHasTheFloorFlatAndTheWallItsHeight) {
  const FloorFrame frame(kFloor, kHazard);
  const FloorHeightMap m = floor_height_map(floor_and_wall(), level_rig(), frame, 0.1, 8.0);
  ASSERT_GT(m.cols, 0);
  ASSERT_GT(m.rows, 0);
  const auto cell = [&](double x, double y) {
    return m.at(static_cast<int>((x - m.x_min_m) / m.cell_m),
                static_cast<int>((y - m.y_min_m) / m.cell_m));
  };
  // The wall's cells (x within 0.2 m of the hazard, y = 0) hold its top; the floor is flat where
  // a row sees it (row 40: z = 5.625 m, y = 2.625; column 33: x = 0.094); the floor beside the
  // wall is below the image's lower edge (row 54), not seen; nor is anything beyond 8 m.
  EXPECT_NEAR(cell(0.05, 0.0), 2.45, 1e-3);
  EXPECT_NEAR(cell(0.09375, 2.625), 0, kHeightTol);
  EXPECT_TRUE(std::isnan(cell(0.3, 0.0)));
  int seen = 0;
  for (const float h : m.height_m) seen += std::isnan(h) ? 0 : 1;
  EXPECT_GT(seen, 100);
  // The floor rows within 8 m of the hazard (33..47: z <= 10 m), every column, and the wall.
  EXPECT_EQ(m.samples, 64 * 15 + 16 * 9);
  EXPECT_LE(m.y_min_m + m.rows * m.cell_m, 8.0 + m.cell_m);
  const json j = floor_height_map_json(m);
  EXPECT_EQ(j["cols"], m.cols);
  EXPECT_EQ(j["height_cm"].size(), static_cast<std::size_t>(m.cols * m.rows));
}

TEST(SetupClick, ThePointAtAPixelIsItsDisparityTriangulatedOrRefused) {
  const Rig rig = level_rig();
  const BackgroundModel b = floor_and_wall();
  const ClickedPoint wall = point_at_pixel(b.disparity, rig, {32, 12}, 3);
  ASSERT_TRUE(wall.ok) << wall.refused;
  EXPECT_NEAR(wall.p_left[0], 0, 1e-9);
  EXPECT_NEAR(wall.p_left[1], (12 - 24) * 3.0 / 60, 1e-9);
  EXPECT_NEAR(wall.p_left[2], 3.0, 1e-9);
  EXPECT_EQ(wall.window, 49);
  EXPECT_EQ(wall.valid, 49);
  // On the floor row 34 (z = 9 m): the window's median row.
  const ClickedPoint floor = point_at_pixel(b.disparity, rig, {10, 34}, 2);
  ASSERT_TRUE(floor.ok);
  EXPECT_NEAR(floor.p_left[2], 9.0, 1e-4);
  EXPECT_NEAR(height_above_floor(floor.p_left, kFloor), 0, 1e-4);
  // The sky (no disparity), off the image, no disparity at all.
  EXPECT_CONTAINS(point_at_pixel(b.disparity, rig, {5, 5}, 3).refused, "too little disparity");
  EXPECT_CONTAINS(point_at_pixel(b.disparity, rig, {64, 10}).refused, "off the image");
  EXPECT_CONTAINS(point_at_pixel(b.disparity, rig, {-1, 10}).refused, "off the image");
  EXPECT_CONTAINS(point_at_pixel(cv::Mat(), rig, {5, 5}).refused, "no disparity yet");
}

fs::path page_files() { return fs::path(HEADLOC_SOURCE_DIR) / "web" / "setup"; }

HttpRequest post(const std::string& path, const std::string& body) {
  return {"POST", path, "", body, "127.0.0.1", true};
}

TEST(SetupService, ServesThePageAndItsDataAndWritesWithEvents) {
  // The box saved below reaches 2.2 m towards the camera, out of this rig's view: saved only
  // because the config sets coverage.warn_only (SetupCoverage below: refused without it).
  TempCell cell("coverage: {warn_only: true}\n");
  const MonitorConfig running = read_monitor_config(cell.config);
  SetupState state(std::chrono::milliseconds(0));
  SetupServiceOptions so{cell.config, cell.dir / "events.jsonl", page_files()};
  SetupService service(so, running, level_rig(), kFloor, floor_and_wall(), state);
  const auto get = [&](const std::string& path) {
    return service.handle({"GET", path, "", "", "127.0.0.1", false});
  };
  // The files, with their type and the page's security headers; anything else is not ours.
  const auto page = get("/setup/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->content_type, "text/html; charset=utf-8");
  EXPECT_CONTAINS(page->body, "<script src=\"setup.js\"></script>");
  EXPECT_CONTAINS(page->extra_headers, "Content-Security-Policy: default-src 'self'");
  EXPECT_EQ(get("/setup/setup.js")->content_type, "text/javascript; charset=utf-8");
  // Opened with a read token, the page's own files carry it; nothing else is copied in.
  const auto with_token =
      service.handle({"GET", "/setup/", "token=read-0123456789", "", "", false});
  EXPECT_CONTAINS(with_token->body, "<script src=\"setup.js?token=read-0123456789\"></script>");
  EXPECT_CONTAINS(with_token->body, "href=\"setup.css?token=read-0123456789\"");
  const auto injected =
      service.handle({"GET", "/setup/", "token=x\"><script>alert(1)</script>", "", "", false});
  EXPECT_EQ(injected->body, page->body);
  EXPECT_EQ(get("/setup")->status, 301);
  EXPECT_FALSE(get("/setup/../cell.yml"));
  EXPECT_FALSE(get("/setup/nothing.js"));
  EXPECT_FALSE(get("/metrics"));
  EXPECT_EQ(get("/setup/frame.jpg")->status, 503);  // no frame yet
  // The geometry: camera, floor frame, zones, S.
  const json g = json::parse(get("/setup/geometry.json")->body);
  EXPECT_EQ(g["K"], json({60.0, 60.0, 32.0, 24.0}));
  EXPECT_EQ(g["frame"]["origin"], json({0.0, 1.5, 3.0}));
  EXPECT_EQ(g["camera_xy"], json({0.0, -3.0}));
  EXPECT_EQ(g["zones"].size(), 2u);
  EXPECT_EQ(g["iso13855"]["s_m"], 1.522);
  const json map = json::parse(get("/setup/map.json")->body);
  EXPECT_TRUE(map["available"].get<bool>());
  // A step and a frame from the run loop.
  MonitorStep step;
  step.state = SafetyState::kWarning;
  step.frame = "0007";
  PersonStatus p;
  p.track_id = 3;
  p.p_left = {0.5, -0.2, 4.0};
  p.distance_m = 1.118;
  step.people = {p};
  state.set_step(step);
  const cv::Mat image(48, 64, CV_8UC3, cv::Scalar(10, 200, 30));
  state.offer_images(image, floor_and_wall().disparity);
  const json live = json::parse(get("/setup/live.json")->body);
  EXPECT_EQ(live["state"], "WARNING");
  EXPECT_EQ(live["people"][0]["id"], 3);
  EXPECT_EQ(live["people"][0]["p_left"], json({0.5, -0.2, 4.0}));
  EXPECT_TRUE(live["separation"].is_null());  // dynamic separation off
  const auto jpeg = get("/setup/frame.jpg");
  EXPECT_EQ(jpeg->status, 200);
  EXPECT_EQ(jpeg->content_type, "image/jpeg");
  // Writes: the zones (400 with the reason, 200 with what was written), then the hazard.
  const std::string before = read(cell.config);
  const auto bad = service.handle(post("/setup/zones", R"({"zones": [{"name": "a",
      "kind": "stop", "distance_m": 0.5}]})"));
  EXPECT_EQ(bad->status, 400);
  EXPECT_CONTAINS(json::parse(bad->body)["error"].get<std::string>(), "ISO 13855");
  EXPECT_EQ(service.handle(post("/setup/zones", "{"))->status, 400);
  EXPECT_EQ(read(cell.config), before);
  const auto saved = service.handle(post("/setup/zones", R"({"zones": [
      {"name": "approach", "kind": "warning", "distance_m": 3.1},
      {"name": "danger", "kind": "stop", "box": {"x": [-1.6, 1.6], "y": [-1.6, 2]}}]})"));
  ASSERT_EQ(saved->status, 200) << saved->body;
  const json s = json::parse(saved->body);
  EXPECT_TRUE(s["written"].get<bool>());
  EXPECT_EQ(s["zones"][1]["box"]["y"], json({-1.6, 2.0}));
  EXPECT_EQ(s["stop_zone"]["reach_m"], 1.6);
  EXPECT_FALSE(s["coverage"]["passed"].get<bool>());
  EXPECT_TRUE(s["coverage"]["warn_only"].get<bool>());
  ASSERT_EQ(s["coverage"]["blind"].size(), 1u);
  EXPECT_CONTAINS(s["coverage"]["blind"][0].get<std::string>(), "stop zone 'danger'");
  EXPECT_EQ(read(cell.dir / "cell.yml.bak"), before);
  EXPECT_EQ(json::parse(get("/setup/geometry.json")->body)["zones"][0]["distance_m"], 3.1);
  // The hazard: a dry run names the point, a write replaces the hazard line.
  const auto probe = service.handle(post("/setup/hazard", R"({"u": 32, "v": 12})"));
  ASSERT_EQ(probe->status, 200) << probe->body;
  EXPECT_EQ(json::parse(probe->body)["hazard_left"], json({0.0, -0.6, 3.0}));
  EXPECT_EQ(json::parse(probe->body)["height_m"], 2.1);
  EXPECT_FALSE(json::parse(probe->body)["written"].get<bool>());
  EXPECT_EQ(service.handle(post("/setup/hazard", R"({"u": 5, "v": 5})"))->status, 409);
  EXPECT_EQ(service.handle(post("/setup/hazard", R"({"u": "5", "v": 5})"))->status, 400);
  const auto set = service.handle(post("/setup/hazard", R"({"u": 10, "v": 34, "dry_run": false})"));
  ASSERT_EQ(set->status, 200) << set->body;
  const MonitorConfig back = read_monitor_config(cell.config);
  EXPECT_NEAR(back.hazard_left[2], 9.0, 1e-3);
  EXPECT_CONTAINS(read(cell.config), "# setup page: pixel (10, 34)");
  EXPECT_EQ(service.handle(post("/setup/elsewhere", "{}")), std::nullopt);
  // The events: one per write, with the old and the new.
  std::ifstream events(cell.dir / "events.jsonl");
  std::vector<json> lines;
  for (std::string l; std::getline(events, l);) lines.push_back(json::parse(l));
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0]["event"], "zones_saved");
  EXPECT_EQ(lines[0]["previous"][0]["distance_m"], 2.6);
  EXPECT_EQ(lines[0]["zones"][0]["distance_m"], 3.1);
  EXPECT_FALSE(lines[0]["coverage_passed"].get<bool>());
  EXPECT_EQ(lines[0]["coverage_blind"].size(), 1u);
  EXPECT_EQ(lines[1]["event"], "hazard_set");
  EXPECT_EQ(lines[1]["previous"], json({0.0, 0.0, 3.0}));
}

// A stop time of 0 and no intrusion distance: S = 2 mm, so that zones small enough for this
// rig's view pass ISO 13855 and only the coverage decides.
constexpr const char* kSmallS =
    "iso13855: {machine_stop_time_ms: 0, monitor_response_time_ms: 1, intrusion_distance_mm: 0}\n";

void set_zones(const TempCell& cell, const std::vector<Zone>& zones) {
  const std::string text = replace_config_zones(read(cell.config), zones, "");
  std::ofstream(cell.config) << text;
}

// The cells of zone i counted from coverage.json alone, by the start-up check's rule (a cell is
// the zone's when its centre ((col0 + col) + 0.5) cell_m + (x0_m - col0 cell_m) is inside;
// not seen: any code but 's'), as web/setup/setup.js counts them.
struct JsonCount {
  int cells = 0, unseen = 0, out = 0;
};
JsonCount count_from_json(const json& j, const Zone& z, int height) {
  JsonCount n;
  const double c = j["cell_m"].get<double>(), x0 = j["x0_m"].get<double>(),
               y0 = j["y0_m"].get<double>();
  const int col0 = j["col0"].get<int>(), row0 = j["row0"].get<int>();
  const json& rows = j["views"][static_cast<std::size_t>(height)];
  for (int r = 0; r < j["rows"].get<int>(); ++r) {
    const std::string line = rows[static_cast<std::size_t>(r)].get<std::string>();
    for (int col = 0; col < j["cols"].get<int>(); ++col) {
      const double x = (col0 + col + 0.5) * c + (x0 - col0 * c);
      const double y = (row0 + r + 0.5) * c + (y0 - row0 * c);
      const bool inside = z.box ? !(x < z.box->x_min_m || x > z.box->x_max_m ||
                                    y < z.box->y_min_m || y > z.box->y_max_m)
                                : !(std::hypot(x, y) > z.distance_m);
      if (!inside) continue;
      ++n.cells;
      const char v = line[static_cast<std::size_t>(col)];
      if (v != 's') ++n.unseen;
      if (v == 'o' || v == 'n') ++n.out;
    }
  }
  return n;
}

TEST(SetupCoverage, CoverageJsonIsTheStartUpMapOfTheRunningZonesReadBack) {
  // A stop box reaching 1.8 m towards the camera: this level rig sees 1.0 m heights from 1.54 m
  // ahead of it (below row 43.5 the 9-px window does not fit: 60 px x 0.5 m / 19.5 px), 1.46 m
  // before the hazard, so its three nearest rows of cells are out of view; the wall hides
  // nothing at 1.0 m.
  TempCell cell(std::string(kSmallS) + "coverage: {warn_only: true}\n");
  set_zones(cell, {{"approach", ZoneKind::kWarning, 2.5},
                   {"danger", ZoneKind::kStop, 0, FloorBox{-0.6, 0.75, -1.8, 0.8}}});
  const MonitorConfig running = read_monitor_config(cell.config);
  const BackgroundModel background = floor_and_wall();
  SetupState state(std::chrono::milliseconds(0));
  SetupService service({cell.config, "", page_files()}, running, level_rig(), kFloor, background,
                       state);
  const auto answer = service.handle({"GET", "/setup/coverage.json", "", "", "127.0.0.1", false});
  ASSERT_TRUE(answer);
  EXPECT_EQ(answer->content_type, "application/json");
  const json j = json::parse(answer->body);
  ASSERT_TRUE(j["available"].get<bool>()) << j.dump();
  // The start-up check's map, computed here the same way.
  const CoverageMap m = monitor_coverage(running, level_rig(), kFloor, &background);
  const CoverageCheck check = check_coverage(m, running.zones, running.coverage);
  EXPECT_EQ(j["cols"], m.cols);
  EXPECT_EQ(j["rows"], m.rows);
  EXPECT_EQ(j["col0"], m.col0);
  EXPECT_EQ(j["x0_m"].get<double>(), m.x0_m);  // the same double
  EXPECT_TRUE(j["occlusion_checked"].get<bool>());
  EXPECT_EQ(j["check"]["height_m"], 1.0);
  EXPECT_EQ(j["check"]["max_uncovered_stop_share"], 0.05);
  EXPECT_FALSE(j["check"]["passed"].get<bool>());
  EXPECT_EQ(j["check"]["passed"].get<bool>(), check.passed());
  ASSERT_EQ(j["check"]["blind"].size(), 1u);
  EXPECT_EQ(j["check"]["blind"][0], check.blind[0]);
  // Every cell's code, and each zone's shares from the JSON's cells by the start-up's rule.
  ASSERT_EQ(j["views"].size(), m.heights_m.size());
  int seen = 0, out = 0;
  for (int h = 0; h < static_cast<int>(m.heights_m.size()); ++h)
    for (int r = 0; r < m.rows; ++r)
      for (int c = 0; c < m.cols; ++c) {
        const char v = j["views"][static_cast<std::size_t>(h)][static_cast<std::size_t>(r)]
                           .get<std::string>()[static_cast<std::size_t>(c)];
        ASSERT_EQ(v, view_code(m.view(h, r, c))) << h << " " << r << " " << c;
        seen += v == 's';
        out += v == 'o';
      }
  EXPECT_GT(seen, 100);
  EXPECT_GT(out, 100);
  const std::vector<ZoneCoverage> zc = zone_coverage(m, running.zones);
  ASSERT_EQ(j["zones"].size(), running.zones.size());
  for (std::size_t i = 0; i < running.zones.size(); ++i)
    for (int h = 0; h < static_cast<int>(m.heights_m.size()); ++h) {
      const JsonCount n = count_from_json(j, running.zones[i], h);
      EXPECT_EQ(n.cells, zc[i].cells);
      EXPECT_EQ(n.unseen, zc[i].unseen[static_cast<std::size_t>(h)]);
      EXPECT_EQ(n.out, zc[i].out_of_view[static_cast<std::size_t>(h)]);
      EXPECT_NEAR(j["zones"][i]["uncovered_share"][static_cast<std::size_t>(h)].get<double>(),
                  zc[i].uncovered_share(h), 5e-5);
    }
  // The stop box is partly seen at 1.0 m: a share strictly between 0 and 1, out of view only.
  const double share = zc[1].uncovered_share(1);
  EXPECT_GT(share, 0.05);
  EXPECT_LT(share, 0.5);
  EXPECT_EQ(zc[1].unseen[1], zc[1].out_of_view[1]);
  EXPECT_EQ(j["check"]["zones"][1]["uncovered_share"][1].get<double>(), round_to(share, 4));
  // Without a background the map is the cameras' view only, and says so.
  SetupService bare({cell.config, "", page_files()}, running, level_rig(), kFloor, std::nullopt,
                    state);
  const json b = json::parse(bare.handle({"GET", "/setup/coverage.json", "", "", "", false})->body);
  EXPECT_TRUE(b["available"].get<bool>());
  EXPECT_FALSE(b["occlusion_checked"].get<bool>());
  EXPECT_CONTAINS(b["note"].get<std::string>(), "no background learned yet");
}

TEST(SetupCoverage, AStopZoneTheStartUpWouldRefuseIsNotSavedAndAValidOneIs) {
  TempCell cell(kSmallS);
  set_zones(cell, {{"approach", ZoneKind::kWarning, 2.5}, {"danger", ZoneKind::kStop, 0.5}});
  const MonitorConfig running = read_monitor_config(cell.config);
  const BackgroundModel background = floor_and_wall();
  SetupState state(std::chrono::milliseconds(0));
  SetupService service({cell.config, cell.dir / "events.jsonl", page_files()}, running, level_rig(),
                       kFloor, background, state);
  const std::string before = read(cell.config);
  // Reaching 1.8 m towards the camera: refused with the start-up's words, dry run or not.
  const std::string blind = R"({"zones": [
      {"name": "approach", "kind": "warning", "distance_m": 2.5},
      {"name": "danger", "kind": "stop", "box": {"x": [-0.6, 0.75], "y": [-1.8, 0.8]}}]})";
  for (const char* dry : {"true", "false"}) {
    const std::string body = blind.substr(0, blind.size() - 1) + ", \"dry_run\": " + dry + "}";
    const auto refused = service.handle(post("/setup/zones", body));
    ASSERT_EQ(refused->status, 400) << refused->body;
    const std::string error = json::parse(refused->body)["error"].get<std::string>();
    EXPECT_CONTAINS(error, "stop zone 'danger'");
    EXPECT_CONTAINS(error, "not seen at 1.0 m (out of the cameras' view)");
    EXPECT_CONTAINS(error, "towards the camera");
    EXPECT_CONTAINS(error, "coverage.max_uncovered_stop_share = 5%");
  }
  EXPECT_EQ(read(cell.config), before);
  EXPECT_FALSE(fs::exists(cell.dir / "cell.yml.bak"));
  EXPECT_FALSE(fs::exists(cell.dir / "events.jsonl"));
  // Pulled in to 1.2 m towards the camera (all seen at 1.0 m): valid, and saved.
  const auto dry = service.handle(post("/setup/zones", R"({"zones": [
      {"name": "approach", "kind": "warning", "distance_m": 2.5},
      {"name": "danger", "kind": "stop", "box": {"x": [-0.6, 0.75], "y": [-1.2, 0.8]}}],
      "dry_run": true})"));
  ASSERT_EQ(dry->status, 200) << dry->body;
  const json d = json::parse(dry->body);
  EXPECT_FALSE(d["written"].get<bool>());
  EXPECT_TRUE(d["coverage"]["passed"].get<bool>());
  EXPECT_EQ(d["coverage"]["zones"][1]["name"], "danger");
  EXPECT_EQ(d["coverage"]["zones"][1]["uncovered_share"][1], 0.0);
  EXPECT_GT(d["coverage"]["zones"][1]["cells"].get<int>(), 200);
  EXPECT_EQ(read(cell.config), before);
  const auto saved = service.handle(post("/setup/zones", R"({"zones": [
      {"name": "approach", "kind": "warning", "distance_m": 2.5},
      {"name": "danger", "kind": "stop", "box": {"x": [-0.6, 0.75], "y": [-1.2, 0.8]}}]})"));
  ASSERT_EQ(saved->status, 200) << saved->body;
  EXPECT_TRUE(json::parse(saved->body)["written"].get<bool>());
  // The file passes the start-up's check as the monitor runs it.
  const MonitorConfig back = read_monitor_config(cell.config);
  EXPECT_TRUE(
      enforce_coverage(back, monitor_coverage(back, level_rig(), kFloor, &background)).passed());
  // Without the coverage inputs (a caller that has no rig) nothing is checked: the page always
  // gives them.
  EXPECT_TRUE(write_config_zones(cell.config, back.zones, true, nullptr).coverage.is_null());
}

TEST(SetupState, StepsAreThrottledUnlessTheStateChanges) {
  SetupState state(std::chrono::milliseconds(60000));  // nothing is due again during the test
  MonitorStep step;
  step.state = SafetyState::kClear;
  step.frame = "0001";
  state.set_step(step);
  step.frame = "0002";
  state.set_step(step);  // too soon, same state: skipped
  EXPECT_EQ(json::parse(state.live_json())["frame"], "0001");
  step.state = SafetyState::kStop;
  step.frame = "0003";
  state.set_step(step);  // a new state always goes through
  EXPECT_EQ(json::parse(state.live_json())["state"], "STOP");
  state.set_ended("end of replay");
  EXPECT_EQ(json::parse(state.live_json())["ended"], "end of replay");
  // Images likewise: the first is kept, the next within the interval is not copied.
  state.offer_images(cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), cv::Mat());
  const auto first = state.jpeg();
  ASSERT_TRUE(first);
  state.offer_images(cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 2, 3)), cv::Mat());
  EXPECT_EQ(state.jpeg(), first);
}

TEST(SetupService, RefusesAFolderWithoutThePage) {
  TempCell cell;
  SetupState state;
  SetupServiceOptions so{cell.config, "", cell.dir};
  EXPECT_THROW(
      SetupService(so, read_monitor_config(cell.config), level_rig(), kFloor, std::nullopt, state),
      FileError);
  EXPECT_THROW(find_setup_files(cell.dir), FileError);
  EXPECT_EQ(find_setup_files(page_files()), page_files());
  const std::string token = random_write_token();
  EXPECT_EQ(token.size(), 32u);
  EXPECT_EQ(token.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_NE(token, random_write_token());
}

}  // namespace
}  // namespace headloc
