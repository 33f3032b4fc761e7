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
#include <string>
#include <vector>

#include "head_perception.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/monitor/attention.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/pose_data.h"
#include "headloc/track/kalman_tracker.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const fs::path kData = fs::path(HEADLOC_SOURCE_DIR) / "data";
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
  SyntheticTextures textures = load_synthetic_textures(kData / "faces");
  add_procedural_textures(textures);
  const HeadLibrary heads = load_head_library(kData / "heads");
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

// A head whose window has no measured depth gets no pose (the estimator says nothing), and the
// others keep theirs: one bad head never fails the frame.
TEST(AttentionRendered, AHeadWithoutDepthHasNoPoseAndTheFrameGoesOn) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  const Rig rig = make_rectified_rig({160, 120}, 150, {80, 60}, 0.12);
  const cv::Mat disparity(120, 160, CV_32F, cv::Scalar(std::numeric_limits<float>::infinity()));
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
