// The locator on rendered workcell scenes (lib/testing workcell_scene.h, TRAIN families only), in
// the configuration head_eval --workcell evaluates: the workcell preset at the rig's disparity
// range, the shipped skin model and verifier, one head per person off (the monitor's).
#include <filesystem>

#include <gtest/gtest.h>

#include "../common/rendered_scenes.h"
#include "headloc/head/head_locator.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/head_mesh.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace headloc {
namespace {

const std::filesystem::path kSource(HEADLOC_SOURCE_DIR);

struct Rendered {
  WorkcellScene ws;
  SyntheticScene scene;
};

// places: empty for TRAIN's own; {kBorder} for head_eval's development set (--place border).
Rendered render_train_scene(int k, std::uint64_t seed,
                            const std::vector<WorkcellPlace>& places = {}) {
  const SyntheticTextures& tex = testing_scenes::workcell_textures();
  const HeadLibrary& lib = testing_scenes::bundled_heads();
  WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  if (!places.empty()) spec.places = places;
  Rendered r{random_workcell_scene(spec, k, seed, tex, lib), {}};
  r.scene = render_scene(r.ws.options, tex);
  return r;
}

// Whether head `truth` of the scene is found within 10 cm with the preset's locator and the given
// centre_front_window_m; valid_share: the share of the head's pixels the engine measured.
bool head_found(const SyntheticScene& scene, size_t truth, double front_window_m,
                double* valid_share = nullptr) {
  LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
  po.disparity.max_disparity = max_disparity_for_rig(scene.rig, 0.8);
  DisparityEngine engine(po.disparity);
  const DisparityResult& dr = engine.compute(scene.left, scene.right);
  if (valid_share) {
    const cv::Mat head = scene.labels == make_label(SyntheticLabel::kHead, static_cast<int>(truth));
    *valid_share = static_cast<double>(cv::countNonZero(head & dr.valid)) /
                   std::max(1, cv::countNonZero(head));
  }
  const SkinClassifier skin(read_skin_model(kSource / "models/skin_default.yml"), po.skin);
  cv::Mat mask;
  skin.classify(scene.left, mask);
  HeadLocatorOptions ho = head_options_for(po.head, po.disparity);
  ho.same_person_radius_m = 0;
  ho.centre_front_window_m = front_window_m;
  const HeadLocatorResult r =
      HeadLocator(scene.rig, ho).locate(scene.left, dr.disparity, mask, scene.right, dr.valid);
  for (const HeadDetection& d : r.heads) {
    if (cv::norm(d.center_left - scene.heads[truth].center_left) <= 0.10) return true;
  }
  return false;
}

// TRAIN check scene 8005 (k 5, wide-base mounting, 1280x720): head 2 is a person carrying a box
// 2.0 m from the camera, 0.2-0.6 m before a wall. With the whole 0.4 m slice the wall behind
// the head is measured with it and the verifier rejects the candidate (head_eval --losses:
// "verifier"); from the head's front surface (centre_front_window_m, the preset's 0.15 m) it is
// found within 10 cm. Found by HEAD_EVAL_DUMP on seeds 8000..8029 (3 heads found only with the
// front surface there, none only without it).
TEST(HeadWorkcell, NearHeadBeforeAWallFoundFromItsFrontSurface) {
  const Rendered r = render_train_scene(5, 8005);
  ASSERT_GT(r.scene.heads.size(), 2u);
  const SyntheticHead& h = r.scene.heads[2];
  ASSERT_TRUE(h.in_image && h.visible_fraction >= 0.5);
  EXPECT_NEAR(cv::norm(h.center_left), 2.0, 0.05);
  EXPECT_EQ(r.ws.info[2].place, WorkcellPlace::kWall);
  EXPECT_FALSE(head_found(r.scene, 2, 0.0));
  EXPECT_TRUE(head_found(r.scene, 2, 0.15));
  EXPECT_DOUBLE_EQ(LocatePipelineOptions::workcell_defaults().head.centre_front_window_m, 0.15);
}

// The SAD window radius of the preset's disparity (right_camera_share: what the engine can match).
const int kBlockRadius = LocatePipelineOptions::workcell_defaults().disparity.block / 2;

// head_eval's development set (TRAIN families, every person cut by the image border: --place
// border, seeds 9000..): scene 9011 (k 11, wide-base, 1280x720). Head 0, 2.1 m away, cut by the
// border, is found within 10 cm. Head 1, 2.0 m away at the left border (true disparity 99 px,
// its pixels in columns 0..85), lies outside the right camera's view: the engine measures
// almost none of its pixels and no candidate is near it ("no window"). Heads cut at the left
// border of wide rigs are this: on the development set all "no window" losses (10 of 86 heads)
// see less than half of them in the right camera (docs/head.md, 2026-12-24 18:00 UTC).
TEST(HeadWorkcell, BorderHeadsFoundUnlessOutsideTheRightCamerasView) {
  const Rendered r = render_train_scene(11, 9011, {WorkcellPlace::kBorder});
  ASSERT_GT(r.scene.heads.size(), 1u);
  for (size_t i = 0; i < 2; ++i) {
    const SyntheticHead& h = r.scene.heads[i];
    ASSERT_TRUE(h.in_image && h.visible_fraction >= 0.5) << i;
    EXPECT_EQ(r.ws.info[i].place, WorkcellPlace::kBorder);
    EXPECT_TRUE(h.box_left.x == 0 || h.box_left.br().x == r.scene.left.cols) << h.box_left;
  }
  double seen_valid = 0, unseen_valid = 0;
  EXPECT_GT(right_camera_share(r.scene, 0, kBlockRadius), 0.9);
  EXPECT_TRUE(head_found(r.scene, 0, 0.15, &seen_valid));
  EXPECT_GT(seen_valid, 0.5);
  EXPECT_EQ(r.scene.heads[1].box_left.x, 0);
  EXPECT_LT(right_camera_share(r.scene, 1, kBlockRadius), 0.05);
  EXPECT_FALSE(head_found(r.scene, 1, 0.15, &unseen_valid));
  EXPECT_LT(unseen_valid, 0.05);
}

}  // namespace
}  // namespace headloc
