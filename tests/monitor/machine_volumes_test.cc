// Machine volumes (machine_volumes.h): the config's list and its refusals, and the monitor's step
// on painted disparity maps: a machine blob inside a volume is no person, the same blob reaching
// out of it (or above it) is, a head always is, a person touching a volume latches it suspect
// until the operator's reset, and every volume starts suspect.
#include "headloc/monitor/machine_volumes.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/monitor.h"
#include "test_cell.h"

namespace headloc {
namespace {

constexpr const char* kCell = R"(
rig: rig.yml
skin_model: skin.yml
hazard: [0.0, 0.5, 4.0]
zones:
  - {name: near, kind: slow, distance_m: 2.5}
  - {name: danger, kind: stop, distance_m: 1.5}
restart_interlock: true
)";

std::string error_of(const std::string& text) {
  try {
    parse_monitor_config(text, "/etc/headloc/cell.yml");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string with_volumes(const std::string& volumes, const std::string& interlock = "true") {
  std::string text = kCell;
  text.replace(text.find("restart_interlock: true"), 23, "restart_interlock: " + interlock);
  return text + "machine_volumes:\n" + volumes;
}

constexpr const char* kArm =
    "  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}, height_m: [0, 1.3]}\n";

TEST(MachineVolumesConfig, ParsesTheListInTheHazardsFloorFrame) {
  const MonitorConfig c = parse_monitor_config(
      with_volumes(std::string(kArm) +
                   "  - {name: slide, box: {x: [1.0, 1.4], y: [0, 0.5]}, height_m: [0.8, 2.0]}\n"),
      "/etc/headloc/cell.yml");
  ASSERT_EQ(c.machine_volumes.size(), 2u);
  EXPECT_EQ(c.machine_volumes[0].name, "arm");
  EXPECT_DOUBLE_EQ(c.machine_volumes[0].box.x_min_m, -0.6);
  EXPECT_DOUBLE_EQ(c.machine_volumes[0].box.y_max_m, 0.4);
  EXPECT_DOUBLE_EQ(c.machine_volumes[0].height_hi_m, 1.3);
  EXPECT_DOUBLE_EQ(c.machine_volumes[1].height_lo_m, 0.8);
  // Absent: none (today's behaviour).
  EXPECT_TRUE(parse_monitor_config(kCell, "/etc/headloc/cell.yml").machine_volumes.empty());
}

TEST(MachineVolumesConfig, MalformedOrAbsurdVolumesAreRefusedNamingTheKey) {
  const auto expect = [](const std::string& text, const std::string& part) {
    const std::string e = error_of(text);
    EXPECT_NE(e.find(part), std::string::npos) << "got: " << e;
    EXPECT_NE(e.find("/etc/headloc/cell.yml"), std::string::npos) << e;
  };
  expect(with_volumes(kArm, "false"), "machine_volumes needs restart_interlock: true");
  expect(with_volumes("  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}}\n"),
         "machine_volumes[0]: missing key 'height_m'");
  expect(with_volumes("  - {name: arm, box: {x: [0.6, -0.6], y: [-0.4, 0.4]}, height_m: [0, 1]}\n"),
         "machine_volumes[0].box.x = [0.6, -0.6]");
  expect(
      with_volumes("  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}, height_m: [1, 0.5]}\n"),
      "machine_volumes[0].height_m = [1, 0.5]");
  expect(
      with_volumes("  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}, height_m: [-1, 1]}\n"),
      "machine_volumes[0].height_m");
  expect(with_volumes("  - {name: arm, box: {x: [-0.6, 0.6]}, height_m: [0, 1]}\n"),
         "machine_volumes[0].box: missing key 'y'");
  expect(with_volumes(
             "  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}, height_m: [0, 1], z: 1}\n"),
         "unknown key 'machine_volumes[0].z'");
  expect(with_volumes("  - {name: arm, box: {x: [-0.6, 0.6], y: [-0.4, 0.4]}, height_m: [0, x]}\n"),
         "machine_volumes[0].height_m[1]");
  expect(with_volumes(std::string(kArm) + kArm), "machine_volumes[1].name = 'arm': duplicate");
  expect(with_volumes("  - {name: far, box: {x: [5, 6], y: [5, 6]}, height_m: [0, 1]}\n"),
         "machine_volumes[0] 'far' lies outside every zone");
  expect(with_volumes("  - {name: huge, box: {x: [-3, 3], y: [-3, 3]}, height_m: [0, 1]}\n"),
         "machine_volumes[0] 'huge' covers 36 m^2 of floor, more than the stop zone 'danger'");
  expect(with_volumes("  {name: arm}\n"), "machine_volumes = ");
}

TEST(MachineVolumes, GeometryOfInsideAndTouch) {
  const MachineVolume v{"arm", {-0.6, 0.6, -0.4, 0.4}, 0.5, 1.3};
  constexpr double kCellM = 0.1;
  const std::vector<cv::Vec2d> in{{0, 0}, {0.5, 0.3}};
  EXPECT_TRUE(blob_inside_volume(v, in, 0.5, 1.3, kCellM));
  EXPECT_TRUE(blob_inside_volume(v, in, 0.41, 1.39, kCellM));  // one cell's tolerance
  EXPECT_FALSE(blob_inside_volume(v, in, 0.5, 1.45, kCellM));  // above its top
  EXPECT_FALSE(blob_inside_volume(v, in, 0.3, 1.2, kCellM));   // below a raised part: legs
  // A cell whose square reaches past the box's side.
  EXPECT_FALSE(blob_inside_volume(v, {{0, 0}, {0.56, 0}}, 0.5, 1.0, kCellM));
  EXPECT_FALSE(blob_inside_volume(v, {}, 0.5, 1.0, kCellM));
  EXPECT_FALSE(blob_inside_volume(v, {{std::nan(""), 0}}, 0.5, 1.0, kCellM));
  // Touch: within one cell (and a half diagonal for a blob's cell point).
  EXPECT_TRUE(blob_touches_volume(v, {{0.76, 0}}, kCellM));
  EXPECT_FALSE(blob_touches_volume(v, {{0.8, 0}}, kCellM));
  EXPECT_TRUE(blob_touches_volume(v, {{std::nan(""), 0}}, kCellM));  // unknown: touches
  EXPECT_TRUE(point_touches_volume(v, {0.69, 0.49}, kCellM));
  EXPECT_FALSE(point_touches_volume(v, {0.71, 0}, kCellM));
}

// The monitor on painted frames: a camera looking level, the floor 1.5 m below, a wall at 6 m;
// the hazard 4 m ahead (its floor frame: x = camera x, y = depth - 4).
constexpr double kF = 240, kB = 0.12;
const cv::Size kSize(320, 240);

// The disparity of depth z, px (as the CV_32F maps store it, in double for cv::Scalar).
double disparity_at(double z) { return static_cast<double>(static_cast<float>(kF * kB / z)); }

struct Slab {
  double x0, x1;  // camera x, metres
  double z;       // depth, metres
  double height;  // above the floor, metres (from the floor up)
};

cv::Mat paint(const std::vector<Slab>& slabs) {
  cv::Mat d(kSize, CV_32F, cv::Scalar(disparity_at(6.0)));
  for (const Slab& s : slabs) {
    const int u0 = static_cast<int>(160 + kF * s.x0 / s.z);
    const int u1 = static_cast<int>(160 + kF * s.x1 / s.z);
    const int v0 = static_cast<int>(120 + kF * (1.5 - s.height) / s.z);
    const int v1 = std::min(kSize.height, static_cast<int>(120 + kF * 1.5 / s.z));
    d(cv::Rect(u0, v0, u1 - u0, v1 - v0)).setTo(disparity_at(s.z));
  }
  return d;
}

MonitorConfig cell_config(bool volumes) {
  MonitorConfig c;
  c.hazard_left = {0, 0.5, 4.0};
  c.floor_plane = cv::Vec4d(0, -1, 0, 1.5);
  c.zones = {{"near", ZoneKind::kSlow, 2.5}, {"danger", ZoneKind::kStop, 1.5}};
  c.state_machine.restart_interlock = true;
  c.state_machine.hold_time_s = 0;
  c.faults.max_processing_ms = 1e4;
  c.faults.frame_deadline_ms = 5000;
  c.faults.watchdog_ms = 5000;
  c.faults.frozen_frames = 0;
  c.faults.rig_check.enabled = false;
  c.faults.lens_check.enabled = false;
  if (volumes) c.machine_volumes = {{"arm", {-0.6, 0.6, -0.4, 0.4}, 0, 1.3}};
  return c;
}

class VolumeCell {
 public:
  explicit VolumeCell(bool volumes)
      : rig_(make_rectified_rig(kSize, kF, {160, 120}, kB)),
        monitor_(cell_config(volumes), rig_, background()) {}

  MonitorStep step(const std::vector<Slab>& slabs, const std::vector<cv::Vec3d>& heads = {},
                   bool reset = false) {
    if (reset) monitor_.request_reset();
    const StereoFrame f = testing_cell::noise_pair(rng_, kSize, std::to_string(index_));
    PerceptionResult p;
    p.disparity = paint(slabs);
    for (const cv::Vec3d& h : heads) p.heads.push_back({h, cv::Rect(150, 40, 20, 20), 1.0});
    return monitor_.step(f, &p, "", steady_now_ns(), 0.1 * index_++);
  }
  Monitor& monitor() { return monitor_; }

 private:
  static BackgroundModel background() {
    BackgroundLearner l;
    l.add(cv::Mat(kSize, CV_32F, cv::Scalar(disparity_at(6.0))));
    return l.finish();
  }
  Rig rig_;
  Monitor monitor_;
  cv::RNG rng_{7};
  int index_ = 0;
};

// Inside the arm's volume (x [-0.6, 0.6], y [-0.4, 0.4] around the hazard, up to 1.3 m).
const Slab kMachine{-0.4, 0.4, 4.0, 1.1};

std::string events_of(const MonitorStep& s) {
  std::string out;
  for (const MachineVolumeStatus& v : s.machine_volumes)
    for (const MachineVolumeStatus::Change& c : v.changes) out += v.name + ":" + c.change + " ";
  return out;
}

TEST(MachineVolumesMonitor, StartsSuspectAndStopsOnTheMachineUntilTheOperatorsReset) {
  VolumeCell cell(true);
  MonitorStep s = cell.step({kMachine});
  EXPECT_EQ(events_of(s), "arm:suspect ");
  ASSERT_EQ(s.machine_volumes.size(), 1u);
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  ASSERT_EQ(s.people.size(), 1u);  // suspect: the machine's blob counts as a person
  EXPECT_EQ(s.people[0].machine_volume, "arm");
  EXPECT_EQ(s.zone_demand, SafetyState::kStop);
  for (int i = 0; i < 3; ++i) {
    s = cell.step({kMachine});
    EXPECT_EQ(s.state, SafetyState::kStop);
    EXPECT_EQ(events_of(s), "");
  }
  s = cell.step({kMachine}, {}, true);
  EXPECT_EQ(events_of(s), "arm:cleared ");
  EXPECT_FALSE(s.machine_volumes[0].suspect);
  EXPECT_EQ(s.machine_volumes[0].machine_blobs, 1);
  EXPECT_TRUE(s.people.empty());
  EXPECT_EQ(s.reset_accepted, std::optional<bool>(true));
  EXPECT_EQ(s.state, SafetyState::kClear);
  // The status line reports the volume.
  EXPECT_NE(status_line(s).find(R"("machine_volumes": [{"name": "arm", "suspect": false, )"
                                R"("machine_blobs": 1}])"),
            std::string::npos)
      << status_line(s);
  // Without volumes the same blob is a person-sized intrusion: STOP, and a reset is refused.
  VolumeCell plain(false);
  for (int i = 0; i < 3; ++i) plain.step({kMachine});
  s = plain.step({kMachine}, {}, true);
  EXPECT_EQ(s.state, SafetyState::kStop);
  EXPECT_EQ(s.reset_accepted, std::optional<bool>(false));
  EXPECT_TRUE(s.machine_volumes.empty());
  EXPECT_EQ(status_line(s).find("machine_volumes"), std::string::npos);
}

// A cell whose volume was cleared by a reset on the machine alone.
VolumeCell& cleared(VolumeCell& cell) {
  cell.step({kMachine});
  const MonitorStep s = cell.step({kMachine}, {}, true);
  EXPECT_EQ(s.state, SafetyState::kClear);
  return cell;
}

TEST(MachineVolumesMonitor, ABlobReachingOutOfTheVolumeOrAboveItIsAPerson) {
  VolumeCell cell(true);
  cleared(cell);
  MonitorStep s = cell.step({{-0.4, 1.0, 4.0, 1.1}});  // the same slab, out past x = 0.6
  ASSERT_EQ(s.people.size(), 1u);
  EXPECT_EQ(s.people[0].machine_volume, "");
  EXPECT_EQ(s.state, SafetyState::kStop);
  VolumeCell tall(true);
  cleared(tall);
  s = tall.step({{-0.4, 0.4, 4.0, 1.6}});  // inside, but 0.3 m above its top
  ASSERT_EQ(s.people.size(), 1u);
  EXPECT_EQ(s.state, SafetyState::kStop);
}

TEST(MachineVolumesMonitor, AHeadInsideTheVolumeIsAlwaysAPersonAndLatchesIt) {
  VolumeCell cell(true);
  cleared(cell);
  MonitorStep s = cell.step({kMachine}, {cv::Vec3d(0.1, -0.2, 4.0)});
  EXPECT_EQ(s.state, SafetyState::kStop);
  EXPECT_EQ(events_of(s), "arm:suspect ");
  bool head = false;
  for (const PersonStatus& p : s.people) head = head || p.from_head;
  EXPECT_TRUE(head);
}

TEST(MachineVolumesMonitor, APersonTouchingTheVolumeLatchesItUntilTheReset) {
  VolumeCell cell(true);
  cleared(cell);
  // A person beside the part, 0.1 m from the volume's side: two blobs, the person's touches.
  MonitorStep s = cell.step({kMachine, {0.7, 1.1, 4.0, 1.7}});
  EXPECT_EQ(s.state, SafetyState::kStop);
  EXPECT_EQ(events_of(s), "arm:suspect ");
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  // The person is gone from view (as if inside the volume, hidden by the part): the machine-only
  // blob now counts as a person, so the state stays STOP.
  for (int i = 0; i < 3; ++i) {
    s = cell.step({kMachine});
    EXPECT_EQ(s.state, SafetyState::kStop) << i;
    ASSERT_EQ(s.people.size(), 1u);
    EXPECT_EQ(s.people[0].machine_volume, "arm");
  }
  // A reset while a person stands in the stop zone elsewhere clears nothing.
  s = cell.step({kMachine, {-1.4, -1.0, 4.0, 1.7}}, {}, true);
  EXPECT_EQ(events_of(s), "");
  EXPECT_EQ(s.state, SafetyState::kStop);
  s = cell.step({kMachine});
  EXPECT_EQ(s.state, SafetyState::kStop);
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  // A reset while a person touches it clears nothing either.
  s = cell.step({kMachine, {0.7, 1.1, 4.0, 1.7}}, {}, true);
  EXPECT_EQ(events_of(s), "");
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  // The operator's reset with only the machine in view.
  s = cell.step({kMachine}, {}, true);
  EXPECT_EQ(events_of(s), "arm:cleared ");
  EXPECT_EQ(s.state, SafetyState::kClear);
}

TEST(MachineVolumesMonitor, AResetOnAFaultyFrameClearsNothing) {
  VolumeCell cell(true);
  cell.step({kMachine});
  // The first frames carry the start-up FAULT only through the state machine; a damaged frame is
  // a fault of its own.
  cell.monitor().request_reset();
  StereoFrame damaged;
  damaged.name = "damaged";
  damaged.damage = "truncated";
  const PerceptionResult p;
  MonitorStep s = cell.monitor().step(damaged, &p, "", steady_now_ns(), 5.0);
  EXPECT_EQ(s.state, SafetyState::kFault);
  ASSERT_EQ(s.machine_volumes.size(), 1u);
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  // The reset was taken by that step, not kept for later.
  s = cell.step({kMachine});
  EXPECT_TRUE(s.machine_volumes[0].suspect);
  EXPECT_NE(s.state, SafetyState::kClear);
}

}  // namespace
}  // namespace headloc
