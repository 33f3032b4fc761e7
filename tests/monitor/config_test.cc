#include "headloc/monitor/config.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iomanip>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/monitor/iso13855.h"

namespace headloc {
namespace {

constexpr double kTol = 1e-9;

const char* const kGood = R"(
rig: rig.yml
skin_model: models/skin.yml
background: background.yml
hazard: [0.0, 1.66, 1.65]
zones:
  - {name: approach, kind: warning, distance_m: 2.6}
  - {name: near, kind: slow, distance_m: 1.8}
  - {name: danger, kind: stop, distance_m: 1.0}
hold_time_s: 0.5
restart_interlock: false
faults: {frame_deadline_ms: 200, max_skew_ms: 8, frozen_frames: 10}
tracking: {gate_m: 0.5, full_search_every: 5}
presence: {min_volume_m3: 0.08}
iso13855: {machine_stop_time_ms: 250, monitor_response_time_ms: 100, intrusion_distance_mm: 850}
heads: {score_threshold: 0.5, max_level_share: 1, centre_front_window_m: 0.2}
outputs:
  mqtt: {host: 127.0.0.1, port: 1884, topic_prefix: plant/cell7, qos: 2}
  modbus: {port: 1503}
)";

// Parses text as if it were /etc/headloc/cell.yml and returns the error message ("" if none).
std::string error_of(const std::string& text) {
  try {
    parse_monitor_config(text, "/etc/headloc/cell.yml");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto pos = text.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return text.replace(pos, from.size(), to);
}

TEST(MonitorConfig, ParsesEveryKeyAndResolvesPathsAgainstTheConfigFile) {
  const MonitorConfig c = parse_monitor_config(kGood, "/etc/headloc/cell.yml");
  EXPECT_EQ(c.rig, std::filesystem::path("/etc/headloc/rig.yml"));
  EXPECT_EQ(c.skin_model, std::filesystem::path("/etc/headloc/models/skin.yml"));
  EXPECT_EQ(c.background, std::filesystem::path("/etc/headloc/background.yml"));
  EXPECT_NEAR(c.hazard_left[1], 1.66, kTol);
  ASSERT_EQ(c.zones.size(), 3u);
  EXPECT_EQ(c.zones[2].name, "danger");
  EXPECT_EQ(c.zones[2].kind, ZoneKind::kStop);
  EXPECT_NEAR(c.zones[1].distance_m, 1.8, kTol);
  EXPECT_NEAR(c.state_machine.hold_time_s, 0.5, kTol);
  EXPECT_FALSE(c.state_machine.restart_interlock);
  EXPECT_NEAR(c.faults.frame_deadline_ms, 200, kTol);
  EXPECT_EQ(c.faults.frozen_frames, 10);
  EXPECT_NEAR(c.tracking.gate_m, 0.5, kTol);
  EXPECT_EQ(c.roi.full_search_every, 5);
  EXPECT_NEAR(c.presence.min_volume_m3, 0.08, kTol);
  ASSERT_TRUE(c.heads.score_threshold);
  EXPECT_NEAR(*c.heads.score_threshold, 0.5, kTol);
  EXPECT_FALSE(c.heads.min_below_fill);  // not given: headloc's default
  ASSERT_TRUE(c.heads.max_level_share);
  EXPECT_NEAR(*c.heads.max_level_share, 1.0, kTol);
  ASSERT_TRUE(c.heads.centre_front_window_m);
  EXPECT_NEAR(*c.heads.centre_front_window_m, 0.2, kTol);
  ASSERT_TRUE(c.mqtt);
  EXPECT_EQ(c.mqtt->port, 1884);
  EXPECT_EQ(c.mqtt->qos, 2);
  EXPECT_EQ(c.mqtt->topic_prefix, "plant/cell7");
  ASSERT_TRUE(c.modbus);
  EXPECT_EQ(c.modbus->bind_address, "127.0.0.1");  // the default: loopback only
  EXPECT_EQ(c.modbus->port, 1503);
}

TEST(MonitorConfig, AbsentOutputsAreOffAndListenersDefaultToLoopback) {
  const std::string minimal =
      "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n";
  const MonitorConfig c = parse_monitor_config(minimal, "cell.yml");
  EXPECT_FALSE(c.mqtt);
  EXPECT_FALSE(c.modbus);
  EXPECT_TRUE(c.state_machine.restart_interlock);
  const MonitorConfig d =
      parse_monitor_config(minimal + "outputs: {mqtt: {}, modbus: {}}\n", "cell.yml");
  ASSERT_TRUE(d.mqtt && d.modbus);
  EXPECT_EQ(d.mqtt->host, "127.0.0.1");
  EXPECT_EQ(d.modbus->bind_address, "127.0.0.1");
}

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

TEST(MonitorConfig, UnknownKeysAreNamed) {
  const std::string m = error_of(std::string(kGood) + "hold_tme_s: 2\n");
  EXPECT_CONTAINS(m, "/etc/headloc/cell.yml");
  EXPECT_CONTAINS(m, "unknown key 'hold_tme_s'");
  EXPECT_CONTAINS(m, "hold_time_s");  // the list of what is allowed
  EXPECT_CONTAINS(error_of(replace(kGood, "qos: 2", "qos: 2, retain: true")),
                  "unknown key 'outputs.mqtt.retain'");
  EXPECT_CONTAINS(error_of(replace(kGood, "{name: near, kind: slow, distance_m: 1.8}",
                                   "{name: near, kind: slow, distance_m: 1.8, colour: red}")),
                  "unknown key 'zones[1].colour'");
  EXPECT_CONTAINS(error_of(replace(kGood, "gate_m: 0.5", "gate: 0.5")),
                  "unknown key 'tracking.gate'");
  EXPECT_CONTAINS(error_of(replace(kGood, "max_level_share: 1", "level: 1")),
                  "unknown key 'heads.level'");
}

TEST(MonitorConfig, OverlappingZonesAreRefused) {
  const std::string m =
      error_of(replace(kGood, "kind: stop, distance_m: 1.0", "kind: stop, distance_m: 2.0"));
  EXPECT_CONTAINS(m, "'danger'");
  EXPECT_CONTAINS(m, "overlaps 'near'");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "kind: slow, distance_m: 1.8", "kind: slow, distance_m: 2.6")),
      "overlaps 'approach'");
  EXPECT_CONTAINS(error_of(replace(kGood, "name: near, kind: slow", "name: near, kind: stop")),
                  "a second zone of kind stop");
  EXPECT_CONTAINS(error_of(replace(kGood, "name: near", "name: danger")), "duplicate zone name");
}

TEST(MonitorConfig, EmptyZonesAndNegativeDistancesAreRefused) {
  const std::string base = "rig: r.yml\nhazard: [0, 0, 2]\n";
  EXPECT_CONTAINS(error_of(base + "zones: []\n"), "zones = []");
  EXPECT_CONTAINS(error_of(base + "zones: []\n"), "at least one zone");
  EXPECT_CONTAINS(error_of(base), "missing key 'zones'");
  const std::string m = error_of(replace(kGood, "distance_m: 1.0", "distance_m: -1.0"));
  EXPECT_CONTAINS(m, "zones[2].distance_m = -1.0");
  EXPECT_CONTAINS(m, "positive distance");
  EXPECT_CONTAINS(error_of(replace(kGood, "distance_m: 1.0", "distance_m: 0")),
                  "zones[2].distance_m = 0");
  EXPECT_CONTAINS(error_of(replace(kGood, "{name: danger, kind: stop, distance_m: 1.0}",
                                   "{name: danger, kind: stop}")),
                  "zones[2]: missing key 'distance_m'");
  EXPECT_CONTAINS(error_of(replace(kGood, "name: danger,", "name: '',")), "zones[2].name is empty");
}

TEST(MonitorConfig, WrongTypesNameTheKeyAndTheValue) {
  EXPECT_CONTAINS(error_of(replace(kGood, "hold_time_s: 0.5", "hold_time_s: soon")),
                  "hold_time_s = soon");
  EXPECT_CONTAINS(error_of(replace(kGood, "hold_time_s: 0.5", "hold_time_s: soon")), "a number");
  EXPECT_CONTAINS(error_of(replace(kGood, "hazard: [0.0, 1.66, 1.65]", "hazard: [0.0, 1.66]")),
                  "hazard = [0.0, 1.66]");
  EXPECT_CONTAINS(error_of(replace(kGood, "hazard: [0.0, 1.66, 1.65]", "hazard: [0.0, x, 1.65]")),
                  "hazard[1] = x");
  EXPECT_CONTAINS(error_of(replace(kGood, "kind: slow", "kind: crawl")), "zones[1].kind = crawl");
  EXPECT_CONTAINS(error_of(replace(kGood, "kind: slow", "kind: crawl")), "warning, slow or stop");
  EXPECT_CONTAINS(error_of(replace(kGood, "restart_interlock: false", "restart_interlock: maybe")),
                  "restart_interlock = maybe");
  EXPECT_CONTAINS(error_of(replace(kGood, "port: 1884", "port: 1884.5")),
                  "outputs.mqtt.port = 1884.5");
  EXPECT_CONTAINS(error_of("rig: r.yml\nhazard: [0, 0, 2]\nzones: 3\n"), "zones = 3");
}

TEST(MonitorConfig, OutOfRangeValuesNameTheField) {
  EXPECT_CONTAINS(error_of(replace(kGood, "qos: 2", "qos: 3")), "outputs.mqtt.qos = 3");
  EXPECT_CONTAINS(error_of(replace(kGood, "port: 1503", "port: 70000")),
                  "outputs.modbus.port = 70000");
  EXPECT_CONTAINS(error_of(replace(kGood, "topic_prefix: plant/cell7", "topic_prefix: plant/#")),
                  "outputs.mqtt.topic_prefix = 'plant/#'");
  EXPECT_CONTAINS(error_of(replace(kGood, "hold_time_s: 0.5", "hold_time_s: -1")),
                  "hold_time_s = -1");
  EXPECT_CONTAINS(error_of(replace(kGood, "max_skew_ms: 8", "max_skew_ms: -8")),
                  "faults.max_skew_ms = -8");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "modbus: {port: 1503}", "modbus: {bind_address: localhost}")),
      "outputs.modbus.bind_address = 'localhost'");
  EXPECT_CONTAINS(error_of(replace(kGood, "hazard: [0.0, 1.66, 1.65]",
                                   "hazard: [0.0, 1.66, 1.65]\nfloor_plane: [0, 2, 0, 1]")),
                  "floor_plane");
  EXPECT_CONTAINS(error_of(replace(kGood, "max_level_share: 1", "max_level_share: 2")),
                  "heads.max_level_share");
  EXPECT_CONTAINS(error_of(replace(kGood, "score_threshold: 0.5", "score_threshold: high")),
                  "heads.score_threshold = high");
  EXPECT_CONTAINS(error_of(replace(kGood, "score_threshold: 0.5", "min_below_fill: -0.5")),
                  "heads.min_below_fill");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "centre_front_window_m: 0.2", "centre_front_window_m: 3")),
      "heads.centre_front_window_m");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "centre_front_window_m: 0.2", "centre_front_window_m: -0.1")),
      "heads.centre_front_window_m");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "centre_front_window_m: 0.2", "centre_front_window_m: deep")),
      "heads.centre_front_window_m");
}

TEST(MonitorConfig, MalformedYamlAndMissingFileAreClear) {
  EXPECT_CONTAINS(error_of("rig: [unclosed\n"), "not valid YAML");
  EXPECT_CONTAINS(error_of(""), "is empty");
  EXPECT_CONTAINS(error_of("- a\n- b\n"), "(top level)");
  try {
    read_monitor_config("/nonexistent/cell.yml");
    FAIL() << "expected an error";
  } catch (const FileError& e) {
    EXPECT_CONTAINS(e.what(), "/nonexistent/cell.yml");
  }
}

// Attention (attention.h): off when absent; on with the defaults and a pose model; every value
// range-checked with the key named; the pose model required and resolved against the config file.
TEST(MonitorConfig, AttentionIsOffWhenAbsentAndParsedWhenGiven) {
  EXPECT_FALSE(parse_monitor_config(kGood, "/etc/headloc/cell.yml").attention.has_value());
  const MonitorConfig c = parse_monitor_config(
      std::string(kGood) +
          "attention: {pose_model: models/pose.yml.gz, facing_limit_deg: 25, max_sigma_deg: 15, "
          "stricter_within_m: 2.2, stricter_steps: 2, pose_align: false}\n",
      "/etc/headloc/cell.yml");
  ASSERT_TRUE(c.attention.has_value());
  EXPECT_EQ(c.attention->pose_model, std::filesystem::path("/etc/headloc/models/pose.yml.gz"));
  EXPECT_NEAR(c.attention->facing_limit_deg, 25, kTol);
  EXPECT_NEAR(c.attention->max_sigma_deg, 15, kTol);
  EXPECT_NEAR(c.attention->stricter_within_m, 2.2, kTol);
  EXPECT_EQ(c.attention->stricter_steps, 2);
  EXPECT_FALSE(c.attention->pose_align);
  const MonitorConfig d = parse_monitor_config(
      std::string(kGood) + "attention: {pose_model: p.yml.gz}\n", "/etc/headloc/cell.yml");
  ASSERT_TRUE(d.attention.has_value());
  EXPECT_NEAR(d.attention->facing_limit_deg, 30, kTol);
  EXPECT_NEAR(d.attention->stricter_within_m, 0, kTol);  // the zone rule is off by default
  EXPECT_TRUE(d.attention->pose_align);                  // two looks by default
  const MonitorConfig t = parse_monitor_config(
      replace(kGood, "tracking: {gate_m: 0.5,", "tracking: {pose_accel_noise: 150, gate_m: 0.5,"),
      "/etc/headloc/cell.yml");
  EXPECT_NEAR(t.tracking.pose_accel_noise, 150, kTol);
}

TEST(MonitorConfig, MalformedAttentionIsRefusedNamingTheKey) {
  const std::string base = std::string(kGood) + "attention: ";
  EXPECT_CONTAINS(error_of(base + "{facing_limit_deg: 30}\n"),
                  "attention: missing key 'pose_model'");
  EXPECT_CONTAINS(error_of(base + "\n"), "attention.pose_model");  // `attention:` alone
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, facing_limit_deg: 0}\n"),
                  "attention.facing_limit_deg = 0");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, facing_limit_deg: 180}\n"),
                  "attention.facing_limit_deg = 180");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, facing_limit_deg: wide}\n"),
                  "attention.facing_limit_deg");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, max_sigma_deg: -1}\n"),
                  "attention.max_sigma_deg = -1");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, stricter_within_m: -0.5}\n"),
                  "attention.stricter_within_m = -0.5");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, stricter_steps: 4}\n"),
                  "attention.stricter_steps = 4");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, stricter_steps: 1.5}\n"),
                  "attention.stricter_steps");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, pose_align: maybe}\n"),
                  "attention.pose_align");
  EXPECT_CONTAINS(error_of(base + "{pose_model: p.yml, facing_limit: 30}\n"), "unknown key");
  EXPECT_CONTAINS(error_of(base + "[1, 2]\n"), "attention");
  EXPECT_CONTAINS(error_of(replace(kGood, "tracking: {gate_m: 0.5,",
                                   "tracking: {pose_min_confidence: 1, gate_m: 0.5,")),
                  "tracking.pose_min_confidence = 1");
}

TEST(MonitorConfig, FloorPlaneComesFromTheConfigOrTheRig) {
  MonitorConfig c = parse_monitor_config(kGood, "cell.yml");
  EXPECT_THROW(resolve_floor_plane(c, std::nullopt), Error);
  const cv::Vec4d rig_plane(0, -1, 0, 2);
  EXPECT_EQ(resolve_floor_plane(c, rig_plane), rig_plane);
  c.floor_plane = cv::Vec4d(0, 0, -1, 3);
  EXPECT_EQ(resolve_floor_plane(c, rig_plane), *c.floor_plane);
}

// yaml-cpp keeps both entries of a repeated key and returns the first: the second zones list
// (here with a stop zone of 0.3 m) would have been ignored without a word.
TEST(MonitorConfig, DuplicateKeysAreRefusedWithTheirLines) {
  const std::string m =
      error_of(std::string(kGood) + "zones:\n  - {name: danger, kind: stop, distance_m: 0.3}\n");
  EXPECT_CONTAINS(m, "/etc/headloc/cell.yml");
  EXPECT_CONTAINS(m, "duplicate key 'zones' (line 20");
  EXPECT_CONTAINS(m, "first at line 6");
  EXPECT_CONTAINS(error_of(replace(kGood, "max_skew_ms: 8", "max_skew_ms: 8, max_skew_ms: 30")),
                  "duplicate key 'faults.max_skew_ms'");
  EXPECT_CONTAINS(error_of(replace(kGood, "{name: near, kind: slow, distance_m: 1.8}",
                                   "{name: near, kind: slow, distance_m: 1.8, distance_m: 0.1}")),
                  "duplicate key 'zones[1].distance_m'");
  EXPECT_CONTAINS(
      error_of(replace(kGood, "modbus: {port: 1503}", "modbus: {port: 1503}\n  mqtt: {}")),
      "duplicate key 'outputs.mqtt'");
}

// yaml-cpp's as<int> reads "01502" as octal (834) and "0x5F2" as hex: integers are read as
// decimal text here, and a leading zero (which YAML 1.1 reads as octal) is refused.
TEST(MonitorConfig, NumbersWithALeadingZeroAreRefusedNotReadAsOctal) {
  const std::string m = error_of(replace(kGood, "port: 1503", "port: 01502"));
  EXPECT_CONTAINS(m, "outputs.modbus.port = 01502");
  EXPECT_CONTAINS(m, "without a leading zero");
  EXPECT_CONTAINS(error_of(replace(kGood, "port: 1503", "port: 0x5de")),
                  "outputs.modbus.port = 0x5de");
  EXPECT_CONTAINS(error_of(replace(kGood, "frozen_frames: 10", "frozen_frames: 010")),
                  "faults.frozen_frames = 010");
  EXPECT_CONTAINS(error_of(replace(kGood, "frame_deadline_ms: 200", "frame_deadline_ms: 0200")),
                  "faults.frame_deadline_ms = 0200");
  EXPECT_CONTAINS(error_of(replace(kGood, "port: 1503", "port: 99999999999")),
                  "outputs.modbus.port = 99999999999");
  // Decimal numbers still read as they always did.
  EXPECT_EQ(parse_monitor_config(replace(kGood, "port: 1503", "port: 0"), "c.yml").modbus->port, 0);
  EXPECT_NEAR(parse_monitor_config(replace(kGood, "hold_time_s: 0.5", "hold_time_s: 0.05"), "c.yml")
                  .state_machine.hold_time_s,
              0.05, kTol);
  EXPECT_EQ(parse_monitor_config(replace(kGood, "qos: 2", "qos: +1"), "c.yml").mqtt->qos, 1);
}

TEST(MonitorConfig, DeadlinesHaveUpperBoundsAndTheWatchdogIsNotShorterThanTheFrameDeadline) {
  EXPECT_CONTAINS(error_of(replace(kGood, "frame_deadline_ms: 200", "frame_deadline_ms: 5001")),
                  "faults.frame_deadline_ms = 5001");
  EXPECT_CONTAINS(error_of(replace(kGood, "frame_deadline_ms: 200", "frame_deadline_ms: 5001")),
                  "at most 5000");
  EXPECT_CONTAINS(error_of(replace(kGood, "frame_deadline_ms: 200",
                                   "frame_deadline_ms: 200, watchdog_ms: 1e5")),
                  "faults.watchdog_ms = 1e+05: expected a positive number of ms, at most 10000");
  const std::string m = error_of(
      replace(kGood, "frame_deadline_ms: 200", "frame_deadline_ms: 400, watchdog_ms: 300"));
  EXPECT_CONTAINS(m, "faults.watchdog_ms = 300");
  EXPECT_CONTAINS(m, "at least faults.frame_deadline_ms (400)");
  EXPECT_NO_THROW(parse_monitor_config(
      replace(kGood, "frame_deadline_ms: 200", "frame_deadline_ms: 5000, watchdog_ms: 10000"),
      "c.yml"));
}

// A floor normal pointing down (d < 0: the camera below the floor) is the same plane, but every
// height changes sign: presence finds nobody and box zones are mirrored.
TEST(MonitorConfig, AFloorNormalPointingAwayFromTheCameraIsRefused) {
  const std::string flipped = replace(kGood, "hazard: [0.0, 1.66, 1.65]",
                                      "hazard: [0.0, 1.66, 1.65]\nfloor_plane: [0, 1, 0, -1.9]");
  const std::string m = error_of(flipped);
  EXPECT_CONTAINS(m, "/etc/headloc/cell.yml");
  EXPECT_CONTAINS(m, "floor_plane = [0, 1, 0, -1.9]");
  EXPECT_CONTAINS(m, "towards the camera");
  EXPECT_CONTAINS(m, "write [0, -1, 0, 1.9]");
  EXPECT_NO_THROW(
      parse_monitor_config(replace(kGood, "hazard: [0.0, 1.66, 1.65]",
                                   "hazard: [0.0, 1.66, 1.65]\nfloor_plane: [0, -1, 0, 1.9]"),
                           "c.yml"));
  // The rig's plane, through resolve_floor_plane, whether or not the config overrides it.
  MonitorConfig c = parse_monitor_config(kGood, "/etc/headloc/cell.yml");
  try {
    resolve_floor_plane(c, cv::Vec4d(0, 1, 0, -2));
    FAIL() << "expected an error";
  } catch (const FileError& e) {
    EXPECT_CONTAINS(e.what(), "/etc/headloc/rig.yml: floor_plane = [0, 1, 0, -2]");
  }
  c.floor_plane = cv::Vec4d(0, -1, 0, 2);
  EXPECT_THROW(resolve_floor_plane(c, cv::Vec4d(0, 1, 0, -2)), FileError);
  c.floor_plane = cv::Vec4d(0, 0.6, 0.8, -2);  // set after parsing: resolve checks it too
  EXPECT_THROW(resolve_floor_plane(c, std::nullopt), FileError);
  EXPECT_THROW(c.validate(), Error);
}

// At start-up (enforce_stop_zone): no stop zone is refused; a stop zone shorter than S is refused
// unless allow_short_stop_zone. "Shorter": a disc's distance_m, a box's nearest side from the
// hazard (0 when the box does not hold the hazard).
TEST(Iso13855, TheStopZoneIsCheckedAtStartUp) {
  MonitorConfig c = parse_monitor_config(kGood, "/etc/headloc/cell.yml");  // S = 1.41 m
  EXPECT_FALSE(c.allow_short_stop_zone);
  try {
    enforce_stop_zone(c);
    FAIL() << "expected an error";
  } catch (const FileError& e) {
    EXPECT_CONTAINS(e.what(), "/etc/headloc/cell.yml: stop zone 'danger' reaches 1.000 m");
    EXPECT_CONTAINS(e.what(), "S = 1.410 m");
    EXPECT_CONTAINS(e.what(), "allow_short_stop_zone: true");
  }
  c.allow_short_stop_zone = true;
  const StopZoneCheck allowed = enforce_stop_zone(c);
  EXPECT_TRUE(allowed.short_zone);
  EXPECT_NEAR(allowed.reach_m, 1.0, kTol);
  EXPECT_NEAR(allowed.minimum_m, 1.41, kTol);
  EXPECT_TRUE(parse_monitor_config(std::string(kGood) + "allow_short_stop_zone: true\n", "c.yml")
                  .allow_short_stop_zone);

  c.zones = {{"approach", ZoneKind::kWarning, 3.0}, {"danger", ZoneKind::kStop, 1.41}};
  EXPECT_FALSE(enforce_stop_zone(c).short_zone);  // exactly S is enough
  // A box: its nearest side counts (y_min = -1.2 here), not its far corner.
  c.zones[1] = {"danger", ZoneKind::kStop, 0, FloorBox{-1.5, 1.5, -1.2, 1.5}};
  EXPECT_NEAR(check_stop_zone(c).reach_m, 1.2, kTol);
  EXPECT_TRUE(check_stop_zone(c).short_zone);
  c.zones[1].box = FloorBox{-1.5, 1.5, -1.5, 1.5};
  EXPECT_FALSE(check_stop_zone(c).short_zone);
  c.zones[1].box = FloorBox{0.5, 2.5, -1.5, 1.5};  // beside the hazard, not around it
  EXPECT_EQ(check_stop_zone(c).reach_m, 0.0);
  EXPECT_TRUE(check_stop_zone(c).short_zone);

  c.zones = {{"approach", ZoneKind::kWarning, 3.0}, {"near", ZoneKind::kSlow, 2.0}};
  try {
    enforce_stop_zone(c);  // even with allow_short_stop_zone
    FAIL() << "expected an error";
  } catch (const FileError& e) {
    EXPECT_CONTAINS(e.what(), "no stop zone");
  }
  EXPECT_CONTAINS(describe_iso13855(c), "no stop zone");  // --print-iso13855 says so too
}

TEST(Iso13855, UsesK1600AboveHalfAMetreAndChecksTheStopZone) {
  constexpr double kMmTol = 1e-6;
  const MonitorConfig c = parse_monitor_config(kGood, "cell.yml");
  const Iso13855Result r = iso13855_minimum_distance(c.iso13855);
  EXPECT_NEAR(r.t_s, 0.35, kMmTol);
  EXPECT_NEAR(r.s_with_2000_mm, 2000 * 0.35 + 850, kMmTol);
  EXPECT_EQ(r.k_mm_s, 1600);
  EXPECT_NEAR(r.s_mm, 1600 * 0.35 + 850, kMmTol);  // 1410 mm
  const std::string text = describe_iso13855(c);
  EXPECT_CONTAINS(text, "S = K * T + C");
  EXPECT_CONTAINS(text, "1410 mm");
  EXPECT_CONTAINS(text, "stop zone 'danger'");
  EXPECT_CONTAINS(text, "TOO SMALL");  // 1.0 m < 1.41 m
  Iso13855Options small;
  small.intrusion_distance_mm = 0;
  small.monitor_response_time_ms = 50;
  small.machine_stop_time_ms = 50;
  const Iso13855Result s = iso13855_minimum_distance(small);
  EXPECT_EQ(s.k_mm_s, 2000);
  EXPECT_NEAR(s.s_mm, 200, kMmTol);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The example shipped in deploy/ must stay valid.
TEST(MonitorConfig, TheDeployExampleParses) {
  const MonitorConfig c =
      read_monitor_config(std::filesystem::path(HEADLOC_SOURCE_DIR) / "deploy/cell.example.yml");
  EXPECT_EQ(c.zones.size(), 3u);
  ASSERT_TRUE(c.modbus);
  EXPECT_EQ(c.modbus->bind_address, "127.0.0.1");
  // Its stop zone satisfies its own ISO 13855 distance.
  EXPECT_NE(describe_iso13855(c).find(": OK"), std::string::npos) << describe_iso13855(c);
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The rows of the key table in docs/monitor.md, between its two marker comments.
std::string documented_key_table() {
  std::ifstream in(std::filesystem::path(HEADLOC_SOURCE_DIR) / "docs/monitor.md");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string doc = ss.str();
  const std::string begin = "<!-- config-keys: begin", end = "<!-- config-keys: end -->";
  const auto a = doc.find(begin), b = doc.find(end);
  if (a == std::string::npos || b == std::string::npos || b < a) return "";
  const auto first_row = doc.find('\n', a) + 1;
  return doc.substr(first_row, b - first_row);
}

std::set<std::string> keys_in(const std::string& table) {
  std::set<std::string> keys;
  std::istringstream lines(table);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("| `", 0) == 0) keys.insert(line.substr(3, line.find('`', 3) - 3));
  return keys;
}

// Every key the parser reads is documented and every documented key is read; the rows (type,
// accepted values, default, meaning) are the parser's table itself.
TEST(MonitorConfigKeys, TheDocsTableIsTheParsersTable) {
  const std::string documented = documented_key_table();
  ASSERT_FALSE(documented.empty())
      << "docs/monitor.md has no <!-- config-keys: begin/end --> block";
  std::set<std::string> table;
  for (const MonitorConfigKey& k : monitor_config_keys()) table.insert(k.key);
  const std::set<std::string> docs = keys_in(documented);
  for (const std::string& k : table) EXPECT_TRUE(docs.count(k)) << k << " is not documented";
  for (const std::string& k : docs) EXPECT_TRUE(table.count(k)) << k << " is documented, not read";
  EXPECT_EQ(documented, monitor_config_keys_markdown())
      << "docs/monitor.md's key table is out of date: paste `headloc-monitor --print-config-keys`";
}

// The table's keys are what the parser accepts: each value key, written with its default, parses
// (and an unknown one next to it does not).
TEST(MonitorConfigKeys, EveryKeyInTheTableIsAccepted) {
  int probed = 0;
  for (const MonitorConfigKey& k : monitor_config_keys()) {
    if (k.type == "section" || k.type == "list" || k.required) continue;
    if (k.key.rfind("outputs.mqtt.tls", 0) == 0 || k.key.find("password") != std::string::npos)
      continue;  // files that must exist, and pairs (tls, password with username): outputs_test
    if (k.default_value == "none" || k.default_value.find(' ') != std::string::npos) continue;
    std::string yaml =
        "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, "
        "distance_m: 1}]\n";
    std::string indent;
    std::string rest = k.key;
    for (auto dot = rest.find('.'); dot != std::string::npos; dot = rest.find('.')) {
      yaml += indent + rest.substr(0, dot) + ":\n";
      indent += "  ";
      rest = rest.substr(dot + 1);
    }
    std::string line = indent;
    line += rest;
    line += ": ";
    line += k.default_value;
    line += "\n";
    // The attention section needs its pose model beside any other key.
    if (k.key.rfind("attention.", 0) == 0) {
      line += indent;
      line += "pose_model: p.yml.gz\n";
    }
    const std::string config = yaml + line;
    EXPECT_NO_THROW(parse_monitor_config(config, "c.yml")) << config;
    std::string typo = config;
    typo += indent;
    typo += rest;
    typo += "_typo: 1\n";
    EXPECT_CONTAINS(error_of(typo), "unknown key");
    ++probed;
  }
  EXPECT_GE(probed, 50);
}

// "accepted" in the table is what validate() accepts: each numeric interval is probed at its
// bounds and just outside them. A comment saying 3..31 where the check says 3..15 fails here.
struct Interval {
  bool ok = false;
  std::optional<double> low, high;
  bool low_open = false, high_open = false;
};

Interval parse_interval(const std::string& text) {
  Interval i;
  std::istringstream in(text);
  char open = 0, comma = 0, close = 0;
  double a = 0, b = 0;
  if ((text[0] == '[' || text[0] == '(') && (in >> open >> a >> comma >> b >> close) &&
      comma == ',' && (close == ']' || close == ')') && in.peek() == EOF) {
    i = {true, a, b, open == '(', close == ')'};
  } else if (text.rfind(">= ", 0) == 0 || text.rfind("> ", 0) == 0) {
    std::istringstream n(text.substr(text.find(' ') + 1));
    if (n >> a && n.peek() == EOF) i = {true, a, std::nullopt, text[1] != '=', false};
  }
  return i;
}

std::string config_with(const MonitorConfigKey& k, double v) {
  std::ostringstream value;
  value << std::setprecision(15) << v;
  std::string yaml =
      "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: a, kind: stop, distance_m: 1}]\n";
  const auto dot = k.key.rfind('.');
  std::string section = k.key.substr(0, dot), leaf = k.key.substr(dot + 1);
  std::string extra;
  // Keys whose own check involves a neighbour: move the neighbour out of the way.
  if (k.key == "faults.frame_deadline_ms") extra = ", watchdog_ms: 10000";
  if (k.key == "presence.min_height_m") extra = ", max_height_m: 1000";
  if (k.key.rfind("attention.", 0) == 0) extra = ", pose_model: p.yml.gz";
  if (dot == std::string::npos) {
    std::string config = yaml;
    config += k.key;
    config += ": ";
    config += value.str();
    config += "\n";
    return config;
  }
  std::string text = leaf + ": " + value.str() + extra;
  for (auto d = section.rfind('.'); d != std::string::npos; d = section.rfind('.')) {
    std::string outer = section.substr(d + 1);
    outer += ": {";
    outer += text;
    outer += "}";
    text = std::move(outer);
    section = section.substr(0, d);
  }
  return yaml + section + ": {" + text + "}\n";
}

TEST(MonitorConfigKeys, TheAcceptedRangesAreWhatValidateAccepts) {
  int probed = 0;
  for (const MonitorConfigKey& k : monitor_config_keys()) {
    if (k.type != "number" && k.type != "integer") continue;
    const Interval i = parse_interval(k.range);
    if (!i.ok) continue;  // a range naming another key: its own tests check it
    const double step = k.type == "integer" ? 1 : 1e-3;
    auto accepted = [&](double v) { return error_of(config_with(k, v)).empty(); };
    if (i.low) {
      EXPECT_EQ(accepted(*i.low), !i.low_open) << k.key << " = " << *i.low << " vs " << k.range;
      EXPECT_TRUE(accepted(*i.low + step)) << k.key << " = " << *i.low + step;
      EXPECT_FALSE(accepted(*i.low - step)) << k.key << " = " << *i.low - step;
    }
    if (i.high) {
      EXPECT_EQ(accepted(*i.high), !i.high_open) << k.key << " = " << *i.high << " vs " << k.range;
      EXPECT_TRUE(accepted(*i.high - step)) << k.key << " = " << *i.high - step;
      EXPECT_FALSE(accepted(*i.high + step)) << k.key << " = " << *i.high + step;
    }
    ++probed;
  }
  EXPECT_GE(probed, 40);
}

}  // namespace
}  // namespace headloc
