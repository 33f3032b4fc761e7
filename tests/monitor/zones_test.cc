// Box zones: the hazard's floor frame, containment, validation, config parsing and the monitor's
// state with a person walking through boxes.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/iso13855.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/zones.h"
#include "test_cell.h"

namespace headloc {
namespace {

constexpr double kTol = 1e-9;

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

Zone box_zone(const std::string& name, ZoneKind kind, double x0, double x1, double y0, double y1) {
  Zone z;
  z.name = name;
  z.kind = kind;
  z.box = FloorBox{x0, x1, y0, y1};
  return z;
}

std::string validation_error(const std::vector<Zone>& zones) {
  try {
    validate_zones(zones);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(FloorFrame, AxesAreTheCameraXAndAwayFromTheCameraOnTheFloor) {
  // Camera 2 m above a level floor (y down): x_floor = camera x, y_floor = camera z (forward).
  const FloorFrame f(cv::Vec4d(0, -1, 0, 2.0), cv::Vec3d(0.5, 1.0, 3.0));
  EXPECT_NEAR(cv::norm(f.origin_left() - cv::Vec3d(0.5, 2.0, 3.0)), 0, kTol);
  EXPECT_NEAR(cv::norm(f.x_axis() - cv::Vec3d(1, 0, 0)), 0, kTol);
  EXPECT_NEAR(cv::norm(f.y_axis() - cv::Vec3d(0, 0, 1)), 0, kTol);
  const cv::Vec2d xy = f.to_floor(cv::Vec3d(1.0, 0.3, 4.5));  // a head, any height
  EXPECT_NEAR(xy[0], 0.5, kTol);
  EXPECT_NEAR(xy[1], 1.5, kTol);
  EXPECT_NEAR(cv::norm(f.to_left(xy) - cv::Vec3d(1.0, 2.0, 4.5)), 0, kTol);
}

TEST(FloorFrame, ATiltedFloorKeepsARightHandedOrthonormalFrame) {
  const double a = 0.5;  // camera pitched down by a
  const cv::Vec3d n(0, -std::cos(a), std::sin(a));
  const cv::Vec4d floor(n[0], n[1], n[2], 1.8);
  const cv::Vec3d hazard(0.2, 0.9, 2.5);
  const FloorFrame f(floor, hazard);
  EXPECT_NEAR(f.x_axis().dot(f.y_axis()), 0, kTol);
  EXPECT_NEAR(f.x_axis().dot(n), 0, kTol);
  EXPECT_NEAR(cv::norm(f.x_axis().cross(f.y_axis()) - n), 0, kTol);
  EXPECT_NEAR(height_above_floor(f.origin_left(), floor), 0, kTol);
  // Floor coordinates give the floor distance.
  const cv::Vec3d p(1.1, 0.1, 3.9);
  EXPECT_NEAR(cv::norm(f.to_floor(p)), floor_distance(hazard, p, floor), 1e-9);
}

TEST(Zones, ABoxHoldsThePointsOfItsRectangleEdgesIncluded) {
  const Zone z = box_zone("b", ZoneKind::kStop, -0.5, 1.0, 0.0, 2.0);
  EXPECT_TRUE(zone_contains(z, {0.0, 1.0}));
  EXPECT_TRUE(zone_contains(z, {1.0, 2.0}));  // a corner
  EXPECT_FALSE(zone_contains(z, {1.01, 1.0}));
  EXPECT_FALSE(zone_contains(z, {0.0, -0.01}));
  EXPECT_TRUE(zone_contains(z, {0.0, -0.05}, 0.1));  // grown by a margin
  EXPECT_NEAR(zone_reach_m(z), 0.0, kTol);           // the hazard is on its edge
  EXPECT_NEAR(zone_reach_m(box_zone("c", ZoneKind::kStop, -0.5, 1.0, -0.7, 2.0)), 0.5, kTol);
}

TEST(Zones, MixedDiscsAndBoxesClassifyByTheStrictestZone) {
  Zone warning{"approach", ZoneKind::kWarning, 3.0, std::nullopt};
  const std::vector<Zone> zones = {warning, box_zone("near", ZoneKind::kSlow, -1.5, 1.5, -1.0, 2.0),
                                   box_zone("danger", ZoneKind::kStop, -0.5, 0.5, -0.5, 1.0)};
  ASSERT_EQ(validation_error(zones), "");
  EXPECT_EQ(classify_floor_point(zones, {0, 2.9}).state, SafetyState::kWarning);
  EXPECT_EQ(classify_floor_point(zones, {0, 1.9}).state, SafetyState::kSlow);
  EXPECT_EQ(classify_floor_point(zones, {0.4, 0.9}).state, SafetyState::kStop);
  EXPECT_EQ(classify_floor_point(zones, {0.4, 0.9}).zone->name, "danger");
  EXPECT_EQ(classify_floor_point(zones, {0, 3.1}).state, SafetyState::kClear);
  EXPECT_EQ(classify_floor_point(zones, {0, 3.1}).zone, nullptr);
  // classify_distance only knows discs.
  EXPECT_EQ(classify_distance(zones, 0.1).state, SafetyState::kWarning);
}

TEST(Zones, DegenerateAndMisplacedBoxesAreRefused) {
  EXPECT_CONTAINS(validation_error({box_zone("b", ZoneKind::kStop, 1.0, 1.0, 0, 1)}),
                  "zones[0] 'b' box x [1, 1] y [0, 1] m: expected a non-empty box");
  EXPECT_CONTAINS(validation_error({box_zone("b", ZoneKind::kStop, 0, 1, 2, -1)}),
                  "expected a non-empty box");
  EXPECT_CONTAINS(validation_error({box_zone("b", ZoneKind::kStop, 0,
                                             std::numeric_limits<double>::quiet_NaN(), 0, 1)}),
                  "expected a non-empty box");
  Zone both = box_zone("b", ZoneKind::kStop, 0, 1, 0, 1);
  both.distance_m = 1;
  EXPECT_CONTAINS(validation_error({both}), "has both distance_m and box");
  // A stop box sticking out of the slow box, a slow box sticking out of the warning disc, a stop
  // disc wider than the slow box, two identical boxes.
  EXPECT_CONTAINS(validation_error({box_zone("near", ZoneKind::kSlow, -1, 1, -1, 1),
                                    box_zone("danger", ZoneKind::kStop, -0.5, 1.2, -0.5, 0.5)}),
                  "'danger' (stop, box x [-0.5, 1.2] y [-0.5, 0.5] m) overlaps 'near'");
  EXPECT_CONTAINS(validation_error({Zone{"approach", ZoneKind::kWarning, 1.5, std::nullopt},
                                    box_zone("near", ZoneKind::kSlow, -1.2, 1.2, -1.2, 1.2)}),
                  "'near' (slow, box x [-1.2, 1.2] y [-1.2, 1.2] m) overlaps 'approach'");
  EXPECT_CONTAINS(validation_error({box_zone("near", ZoneKind::kSlow, -1, 1, -1, 1),
                                    Zone{"danger", ZoneKind::kStop, 1.1, std::nullopt}}),
                  "'danger' (stop, distance_m = 1.1) overlaps 'near'");
  EXPECT_CONTAINS(validation_error({box_zone("near", ZoneKind::kSlow, -1, 1, -1, 1),
                                    box_zone("danger", ZoneKind::kStop, -1, 1, -1, 1)}),
                  "overlaps 'near'");
  // Inside, edges touching: fine.
  EXPECT_EQ(validation_error({box_zone("near", ZoneKind::kSlow, -1, 1, -1, 1),
                              box_zone("danger", ZoneKind::kStop, -1, 1, -0.5, 0.5),
                              Zone{"approach", ZoneKind::kWarning, std::sqrt(2.0), std::nullopt}}),
            "");
}

std::string config_error(const std::string& zones_yaml) {
  try {
    parse_monitor_config("rig: r.yml\nhazard: [0, 1, 3]\nzones:\n" + zones_yaml, "/cell.yml");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(BoxZoneConfig, BoxesAreReadInTheFloorFrame) {
  const MonitorConfig c = parse_monitor_config(
      "rig: r.yml\nhazard: [0, 1, 3]\nzones:\n"
      "  - {name: approach, kind: warning, distance_m: 3.5}\n"
      "  - {name: near, kind: slow, box: {x: [-1.5, 1.5], y: [-1.0, 2.0]}}\n"
      "  - name: danger\n    kind: stop\n    box:\n      x: [-0.5, 0.5]\n      y: [-0.5, 1]\n",
      "/cell.yml");
  ASSERT_EQ(c.zones.size(), 3u);
  EXPECT_FALSE(c.zones[0].box);
  ASSERT_TRUE(c.zones[1].box);
  EXPECT_NEAR(c.zones[1].box->x_min_m, -1.5, kTol);
  EXPECT_NEAR(c.zones[1].box->x_max_m, 1.5, kTol);
  EXPECT_NEAR(c.zones[1].box->y_min_m, -1.0, kTol);
  EXPECT_NEAR(c.zones[1].box->y_max_m, 2.0, kTol);
  ASSERT_TRUE(c.zones[2].box);
  EXPECT_NEAR(c.zones[2].box->y_max_m, 1.0, kTol);
  EXPECT_EQ(c.zones[2].distance_m, 0.0);
}

TEST(BoxZoneConfig, MalformedBoxesAreNamed) {
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [0, 1], y: [0, 1], z: [0, 1]}}"),
                  "unknown key 'zones[0].box.z'");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [0, 1]}}"),
                  "zones[0].box: missing key 'y'");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [0, 1, 2], y: [0, 1]}}"),
                  "zones[0].box.x = [0, 1, 2]");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [0, 1, 2], y: [0, 1]}}"),
                  "a list of 2 numbers");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [1, 0], y: [0, 1]}}"),
                  "zones[0].box.x = [1, 0] (line 4): expected [min, max] with min < max");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: {x: [0, a], y: [0, 1]}}"),
                  "zones[0].box.x[1] = a");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, box: [0, 1, 0, 1]}"),
                  "zones[0].box = [0, 1, 0, 1]");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop, distance_m: 1, box: {x: [0, 1], y: [0, "
                               "1]}}"),
                  "zones[0]: both 'distance_m' and 'box'");
  EXPECT_CONTAINS(config_error("  - {name: d, kind: stop}"),
                  "zones[0]: missing key 'distance_m' (or 'box')");
  EXPECT_CONTAINS(config_error("  - {name: n, kind: slow, box: {x: [-1, 1], y: [-1, 1]}}\n"
                               "  - {name: d, kind: stop, box: {x: [-2, 0], y: [-1, 1]}}"),
                  "'d' (stop, box x [-2, 0] y [-1, 1] m) overlaps 'n'");
}

TEST(BoxZoneConfig, Iso13855ChecksTheNearestBoxSide) {
  const MonitorConfig c = parse_monitor_config(
      "rig: r.yml\nhazard: [0, 1, 3]\nzones:\n"
      "  - {name: danger, kind: stop, box: {x: [-2.0, 2.0], y: [-1.5, 2.5]}}\n"
      "iso13855: {machine_stop_time_ms: 300, monitor_response_time_ms: 120, "
      "intrusion_distance_mm: 850}\n",
      "/cell.yml");
  const std::string text = describe_iso13855(c);
  EXPECT_CONTAINS(text, "stop zone 'danger': nearest box side 1.500 m < S 1.522 m");
  EXPECT_CONTAINS(text, "TOO SMALL");  // S = 1600 * 0.42 + 850 = 1522 mm > 1.5 m
}

// The monitor of the box-zone tests: the floor 2 m below the camera, the hazard on it 3 m ahead,
// no hold, no interlock, one track for every jump of the person.
MonitorConfig box_monitor_config() {
  MonitorConfig c;
  c.hazard_left = {0, 1.0, 3.0};
  c.floor_plane = cv::Vec4d(0, -1, 0, 2.0);
  c.state_machine.restart_interlock = false;
  c.state_machine.hold_time_s = 0;
  testing_cell::allow_slow_frames(c.faults);
  c.tracking.gate_m = 3.0;  // one person: every jump below is the same track
  return c;
}

// One monitor step on a fresh random 64x48 pair with one head at head (left rectified frame).
MonitorStep step_with_head(Monitor& monitor, cv::RNG& rng, const cv::Vec3d& head, double t) {
  const StereoFrame f = testing_cell::noise_pair(rng, {64, 48}, std::to_string(t));
  PerceptionResult p;
  p.heads.push_back({head, cv::Rect(10, 10, 8, 8), 1.0});
  return monitor.step(f, &p, "", steady_now_ns(), t);
}

// A person walks along the floor y axis through a slow box and a stop box (the monitor's state
// follows the box they stand in, the distance reported stays the floor distance to the hazard).
TEST(BoxZoneMonitor, TheStateFollowsTheBoxThePersonIsIn) {
  MonitorConfig c = box_monitor_config();
  c.zones = {box_zone("near", ZoneKind::kSlow, -0.5, 0.5, -2.0, 1.0),
             box_zone("danger", ZoneKind::kStop, -0.5, 0.5, -1.0, 0.2)};
  c.person_margin_m = 0;  // the boxes' own edges (the margin: PersonMarginReachesFurther)
  Monitor monitor(c, make_rectified_rig({64, 48}, 60, {32, 24}, 0.1), std::nullopt);
  cv::RNG rng(3);
  struct Case {
    double floor_y;  // where the person stands along the floor y axis (z in the camera frame)
    double floor_x;
    SafetyState expected;
  };
  // Beyond the boxes, in the slow box, in the stop box, beside the boxes (x outside), back.
  const Case cases[] = {{2.0, 0, SafetyState::kClear}, {0.8, 0, SafetyState::kSlow},
                        {0.1, 0, SafetyState::kStop},  {0.1, 0.7, SafetyState::kClear},
                        {-1.5, 0, SafetyState::kSlow}, {-1.5, 0.6, SafetyState::kClear}};
  double t = 0;
  for (const Case& k : cases) {
    // Two frames per position: the first may be a tracker birth, the state must hold on both.
    for (int rep = 0; rep < 2; ++rep) {
      const cv::Vec3d head(k.floor_x, 0.25, 3.0 + k.floor_y);  // 1.75 m above the floor
      t += 1.0;
      const MonitorStep s = step_with_head(monitor, rng, head, t);
      ASSERT_TRUE(s.faults.empty()) << s.faults.front();
      EXPECT_EQ(s.state, k.expected) << "at floor (" << k.floor_x << ", " << k.floor_y << ")";
      ASSERT_TRUE(s.nearest_m);
      EXPECT_NEAR(*s.nearest_m, std::hypot(k.floor_x, k.floor_y), 1e-9);
      ASSERT_FALSE(s.people.empty());
      EXPECT_EQ(s.people[0].box, cv::Rect(10, 10, 8, 8));
      if (k.expected == SafetyState::kStop) {
        EXPECT_EQ(s.people[0].zone, "danger");
        ASSERT_TRUE(s.transition || rep == 1);
        if (s.transition) {
          EXPECT_CONTAINS(s.transition->reason, "in zone danger (stop, box x");
        }
      }
    }
  }
}

// person_margin_m (default 0.3 m): a person counts that much nearer to every zone than measured,
// for what the measured point leaves out (a foot, a hand, a carried box). Measured 0.25 m beyond
// a disc stop zone and 0.2 m beside a stop box: STOP with the default margin, not without it.
TEST(BoxZoneMonitor, PersonMarginReachesFurther) {
  for (const double margin : {0.0, MonitorConfig{}.person_margin_m}) {
    MonitorConfig c = box_monitor_config();
    c.person_margin_m = margin;
    for (const bool box : {false, true}) {
      c.zones = {box ? box_zone("danger", ZoneKind::kStop, -0.5, 0.5, -1.0, 0.2)
                     : Zone{"danger", ZoneKind::kStop, 1.0, std::nullopt}};
      Monitor monitor(c, make_rectified_rig({64, 48}, 60, {32, 24}, 0.1), std::nullopt);
      cv::RNG rng(5);
      const cv::Vec3d head = box ? cv::Vec3d(0.7, 0.25, 3.0) : cv::Vec3d(0, 0.25, 4.25);
      MonitorStep s;
      for (int rep = 0; rep < 2; ++rep) s = step_with_head(monitor, rng, head, 1.0 + rep);
      const SafetyState expected = margin > 0.25 ? SafetyState::kStop : SafetyState::kClear;
      EXPECT_EQ(s.state, expected) << "margin " << margin << (box ? " box" : " disc");
    }
  }
}

}  // namespace
}  // namespace headloc
