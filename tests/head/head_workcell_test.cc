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

Rendered render_train_scene(int k, std::uint64_t seed) {
  const SyntheticTextures& tex = testing_scenes::workcell_textures();
  const HeadLibrary& lib = testing_scenes::bundled_heads();
  Rendered r{random_workcell_scene(workcell_domain(WorkcellDomain::kTrain), k, seed, tex, lib), {}};
  r.scene = render_scene(r.ws.options, tex);
  return r;
}

// Whether head `truth` of the scene is found within 10 cm with the preset's locator and the given
// centre_front_window_m.
bool head_found(const SyntheticScene& scene, size_t truth, double front_window_m) {
  LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
  po.disparity.max_disparity = max_disparity_for_rig(scene.rig, 0.8);
  DisparityEngine engine(po.disparity);
  const DisparityResult& dr = engine.compute(scene.left, scene.right);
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

}  // namespace
}  // namespace headloc
