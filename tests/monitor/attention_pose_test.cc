// Attention on rendered heads with the shipped pose model: the monitor program's pose step
// (estimate_head_poses, head_perception.h) on rendered views of held-back faces (data/heads
// identities 2 and 3, never in the shipped model's training), through the sensor effects and the
// SAD stereo; the tracker's pose from the estimate; the attention judged against a hazard placed
// in the true face direction (facing) or 90 degrees beside it (away).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "../common/rendered_scenes.h"
#include "head_perception.h"
#include "headloc/core/timer.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/monitor/attention.h"
#include "headloc/monitor/monitor.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/sensor_effects.h"
#include "headloc/track/kalman_tracker.h"
#include "test_cell.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const fs::path kModels = fs::path(HEADLOC_SOURCE_DIR) / "models";

// The rotation of v about the unit axis u by angle a (Rodrigues).
cv::Vec3d rotate(const cv::Vec3d& v, const cv::Vec3d& u, double a) {
  return v * std::cos(a) + u.cross(v) * std::sin(a) + u * u.dot(v) * (1 - std::cos(a));
}

struct Tally {
  int right = 0, wrong = 0, unknown = 0;
  int total() const { return right + wrong + unknown; }
};

TEST(AttentionRendered, ShippedModelTellsFacingFromAwayOnHeldBackFaces) {
  constexpr int kViews = 32;
  constexpr double kMinShareRight = 0.65;  // a constant answer gets 0.5 (half face the hazard)
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  const SyntheticTextures& textures = testing_scenes::workcell_textures();
  const HeadLibrary& heads = testing_scenes::bundled_heads();
  PoseSceneOptions so;
  so.min_depth_m = 1.0;
  so.max_depth_m = 2.5;
  so.max_pitch_deg = 20;
  DisparityOptions disp = LocatePipelineOptions::workcell_defaults().disparity;
  disp.max_disparity = std::max(
      disp.max_disparity,
      (static_cast<int>(so.max_focal_px * so.max_baseline_m / so.min_depth_m) / 16 + 1) * 16);
  DisparityEngine engine(disp);
  AttentionOptions single;  // one frame: the estimate's own sd decides what is known
  single.pose_model = "shipped";
  AttentionOptions any = single;  // every estimate judged, whatever its sd
  any.max_sigma_deg = 180;
  const cv::Vec3d up(0, -1, 0);  // pose views: a level camera
  Tally t_single, t_any;
  int facing_truth = 0;
  for (int v = 0; v < kViews; ++v) {
    const PoseView view = render_pose_view(heads, {2, 3}, 7000 + v / 4, v % 4, 21, textures, so);
    const DisparityResult& dr = engine.compute(view.scene.left, view.scene.right);
    const cv::Vec3d face_true =
        *face_direction_left(view.center_true, view.angles_deg[0], view.angles_deg[1], up);
    const bool facing = v % 2 == 0;
    const cv::Vec3d hazard =
        view.center_true + 1.5 * (facing ? face_true : rotate(face_true, up, CV_PI / 2));
    facing_truth += facing;
    std::vector<HeadObservation> obs{{view.center_given, cv::Rect(), 1.0}};
    std::vector<std::string> errors;
    estimate_head_poses(PoseEstimator(model, PoseCamera::from_rig(view.scene.rig)), dr.disparity,
                        dr.valid, view.scene.left, obs, errors);
    EXPECT_TRUE(errors.empty()) << errors.front();
    KalmanTracker tracker;
    tracker.update(0, {view.center_given}, {obs[0].pose});
    const Track& track = tracker.tracks()[0];
    for (auto [options, tally] : {std::pair{&single, &t_single}, std::pair{&any, &t_any}}) {
      const Attention a = judge_attention(&track, hazard, up, *options).attention;
      if (a == Attention::kUnknown)
        ++tally->unknown;
      else if ((a == Attention::kFacing) == facing)
        ++tally->right;
      else
        ++tally->wrong;
    }
  }
  std::cout << "attention on " << kViews << " rendered held-back views (1-2.5 m, " << facing_truth
            << " facing): judged whatever the sd: " << t_any.right << " right, " << t_any.wrong
            << " wrong, " << t_any.unknown << " unknown; with max_sigma_deg "
            << single.max_sigma_deg << " on one frame: " << t_single.right << " right, "
            << t_single.wrong << " wrong, " << t_single.unknown << " unknown\n";
  EXPECT_GE(t_any.right, kMinShareRight * t_any.total());
  // Doubt is reported as unknown, never as a confident wrong answer more often than right.
  EXPECT_LE(t_single.wrong, t_single.right + t_single.unknown);
}

// A rendered replay through the monitor: one held-back person (a mesh of data/heads identities 2
// and 3) standing 1.6 m in front of a level camera, the hazard 1.2 m from the head in the
// direction of a head turned 30 deg to the camera's +x; the person either holds the head there
// (facing) or turns it to -50 deg (80 deg from the hazard: away). Each frame is rendered with its
// own noise and sensor effects, the SAD disparity computed, the pose estimated by the program's
// pose step and fed to the monitor with the head (zones: slow 2.5 m, stop 0.4 m; zone rule within
// 2.0 m, one level). After the tracker has smoothed a few frames the attention is right, and the
// rule makes the state STOP for the person facing away (or not known to face), SLOW for the one
// facing the hazard.
struct RenderedRun {
  int facing = 0, away = 0, unknown = 0;
  std::vector<SafetyState> states;
};

RenderedRun run_rendered_person(double head_yaw_deg, double hazard_yaw_deg, const PoseModel& model,
                                const HeadLibrary& heads, const SyntheticTextures& textures,
                                int frames) {
  constexpr double kDeg = CV_PI / 180.0;
  SyntheticPerson p;
  p.head_mesh = 0;
  p.head_height_m = 0.23;
  p.height_m = 1.75;
  p.skin_bgr = {120, 150, 190};
  p.floor_xy_m = {0.35, 1.6};
  p.head_yaw_rad = head_yaw_deg * kDeg;  // the body faces the camera; the head turns
  SyntheticSceneOptions s;
  s.image_size = {352, 256};
  s.focal_px = 480;
  s.baseline_m = 0.12;
  s.camera_height_m = p.height_m - p.head_height_m / 2;  // level, at the head centre's height
  s.tilt_rad = 0;
  s.room_depth_m = 4.0;
  s.room_half_width_m = 3.0;
  s.head_meshes = {std::make_shared<const HeadMesh>(mix_head_meshes(
      *heads.neutral, {heads.identities[2].get(), heads.identities[3].get()}, {0.6, -0.4}))};
  s.people = {p};
  s.threads = 2;
  DisparityEngine engine(LocatePipelineOptions::workcell_defaults().disparity);
  RenderedRun out;
  std::optional<Monitor> monitor;
  for (int i = 0; i < frames; ++i) {
    s.seed = 100 + static_cast<std::uint64_t>(i);
    SyntheticScene scene = render_scene(s, textures);
    const SensorEffectsResult fx =
        apply_sensor_effects(StereoPair{scene.left, scene.right, {}, {}}, scene.rig,
                             realistic_sensor_effects(7), static_cast<std::uint64_t>(i));
    const cv::Vec3d head = scene.heads.at(0).center_left;
    if (!monitor) {
      MonitorConfig c;
      // 1.2 m from the head along the face direction of yaw hazard_yaw_deg (pitch 0).
      c.hazard_left = head + 1.2 * *face_direction_left(head, hazard_yaw_deg, 0, {0, -1, 0});
      c.floor_plane = cv::Vec4d(0, -1, 0, s.camera_height_m);
      c.zones = {{"near", ZoneKind::kSlow, 2.5}, {"danger", ZoneKind::kStop, 0.4}};
      c.person_margin_m = 0;
      c.state_machine.restart_interlock = false;
      c.state_machine.hold_time_s = 0;
      testing_cell::allow_slow_frames(c.faults);
      c.faults.rig_check.enabled = false;
      c.faults.lens_check.enabled = false;
      AttentionOptions a;
      a.pose_model = "shipped";
      a.stricter_within_m = 2.0;
      c.attention = a;
      monitor.emplace(c, scene.rig, std::nullopt);
    }
    const DisparityResult& dr = engine.compute(fx.left, fx.right);
    PerceptionResult r;
    r.heads.emplace_back(head, scene.heads[0].box_left, 1.0);
    estimate_head_poses(PoseEstimator(model, PoseCamera::from_rig(scene.rig)), dr.disparity,
                        dr.valid, fx.left, r.heads, r.pose_errors);
    StereoFrame f;
    f.left = fx.left;
    f.right = fx.right;
    f.t_left_ns = f.t_right_ns = steady_now_ns();
    f.name = std::to_string(i);
    const MonitorStep step = monitor->step(f, &r, "", steady_now_ns(), 1.0 + i / 15.0);
    out.states.push_back(step.state);
    if (i < frames / 2 || step.people.empty() || !step.people[0].attention) continue;
    const Attention a = step.people[0].attention->attention;
    (a == Attention::kFacing ? out.facing : a == Attention::kAway ? out.away : out.unknown)++;
  }
  return out;
}

TEST(AttentionRendered, AReplayedPersonFacingTheHazardAndOneFacingAway) {
  constexpr int kFrames = 12;
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  const SyntheticTextures& textures = testing_scenes::workcell_textures();
  const HeadLibrary& heads = testing_scenes::bundled_heads();
  const RenderedRun facing = run_rendered_person(30, 30, model, heads, textures, kFrames);
  const RenderedRun away = run_rendered_person(-50, 30, model, heads, textures, kFrames);
  std::cout << "rendered replay, last " << kFrames / 2 << " frames: facing person -> "
            << facing.facing << " facing, " << facing.away << " away, " << facing.unknown
            << " unknown; away person -> " << away.facing << " facing, " << away.away << " away, "
            << away.unknown << " unknown\n";
  EXPECT_GT(facing.facing, facing.away + facing.unknown);
  EXPECT_EQ(away.facing, 0);
  EXPECT_GT(away.away, 0);
  // The rule: STOP for the person not facing the hazard, the zones' SLOW for the one facing it.
  for (int i = kFrames / 2; i < kFrames; ++i) {
    EXPECT_EQ(away.states[static_cast<std::size_t>(i)], SafetyState::kStop) << "frame " << i;
    EXPECT_EQ(facing.states[static_cast<std::size_t>(i)], SafetyState::kSlow) << "frame " << i;
  }
}

// A head whose window has no measured depth gets no pose (the estimator says nothing), and the
// others keep theirs: one bad head never fails the frame.
TEST(AttentionRendered, AHeadWithoutDepthHasNoPoseAndTheFrameGoesOn) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  const Rig rig = make_rectified_rig({160, 120}, 150, {80, 60}, 0.12);
  const cv::Mat disparity(120, 160, CV_32F, cv::Scalar(std::numeric_limits<double>::infinity()));
  const cv::Mat valid(120, 160, CV_8U, cv::Scalar(0));
  const cv::Mat left(120, 160, CV_8UC3, cv::Scalar(90, 110, 140));
  std::vector<HeadObservation> obs{{{0, 0, 1.5}, cv::Rect(), 1.0},
                                   {{0.2, 0, -1.0}, cv::Rect(), 1.0}};  // behind the camera
  obs[0].pose = PoseMeasurement{};                                      // stale: must be cleared
  std::vector<std::string> errors;
  estimate_head_poses(PoseEstimator(model, PoseCamera::from_rig(rig)), disparity, valid, left, obs,
                      errors);
  EXPECT_FALSE(obs[0].pose);
  EXPECT_FALSE(obs[1].pose);
}

}  // namespace
}  // namespace headloc
