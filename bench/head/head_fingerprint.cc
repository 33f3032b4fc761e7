// Every output of the head locator at full precision (hexadecimal floats), for checking that a
// speed change left the results bit for bit as they were: run two builds and diff their outputs.
//   head_fingerprint [--scenes N] [--first-seed S]
// For N workcell scenes of each domain (TRAIN, TEST; seeds S.., the head_eval --workcell scenes
// with its 'auto' disparity range) it prints, per scene: LocatePipeline::run on the grey pair
// (the `headloc locate` path, monitor configuration), and HeadLocator::locate on the BGR pair
// three ways: the monitor configuration (the verifier, futile measurements skipped), the same
// measuring and keeping every candidate (keep_rejected), and the hand-set cuts. Each head and
// rejected candidate with every field, the counts and the floor.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>

#include "headloc/head/head_locator.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace {

using namespace headloc;

void print_head(const char* kind, const HeadDetection& h) {
  std::printf("%s box %d %d %d %d c %a %a %a s %a C %a P %a rel %a %a %d se %a blk %a %a\n", kind,
              h.box.x, h.box.y, h.box.width, h.box.height, h.center_left[0], h.center_left[1],
              h.center_left[2], h.score, h.correlation, h.skin_share, h.relief_m, h.relief_t,
              h.relief_photometric ? 1 : 0, h.relief_se_m, h.relief_block_m, h.relief_block_t);
  std::printf(
      "  wr %a side %a above %a level %a below %a h %a slice %d do %d fit %d spread %a "
      "fill %a p %a why '%s'\n",
      h.width_ratio, h.side_fill, h.above_fill, h.level_share, h.below_fill, h.height_m, h.slice,
      h.depth_only ? 1 : 0, h.relief_fitted ? 1 : 0, h.depth_spread_m, h.measured_fill,
      h.probability, h.rejected_by);
  std::printf("  shape");
  for (size_t k = 0; k < h.shape_dz.size(); ++k)
    std::printf(" %a/%a", static_cast<double>(h.shape_dz[k]),
                static_cast<double>(h.shape_measured[k]));
  std::printf("\n");
}

void print_result(const char* what, const HeadLocatorResult& r) {
  const HeadRejections& j = r.rejections;
  std::printf("%s: heads %zu rejected %zu candidates %zu slices %d windows %lld %lld %lld floor %d",
              what, r.heads.size(), r.rejected.size(), r.candidates.size(), r.slices_searched,
              static_cast<long long>(r.windows_total),
              static_cast<long long>(r.windows_in_geometry),
              static_cast<long long>(r.windows_scored), r.floor_known ? 1 : 0);
  if (r.floor_plane) {
    const cv::Vec4d& p = *r.floor_plane;
    std::printf(" %a %a %a %a", p[0], p[1], p[2], p[3]);
  }
  std::printf("\n  rej %d %d %d %d %d %d %d %d %d %d %d %d %d %d skipped %d %d\n", j.score, j.flat,
              j.too_deep, j.size, j.on_surface, j.covered, j.inside, j.below, j.no_body, j.level,
              j.height, j.haar, j.no_depth, j.verifier, r.rest_skipped, r.photometric_skipped);
  for (const HeadDetection& h : r.heads) print_head(" head", h);
  for (const HeadDetection& h : r.rejected) print_head(" rejected", h);
  for (const HeadDetection& h : r.candidates) {
    std::printf(" cand %d %d %d %d %a %d\n", h.box.x, h.box.y, h.box.width, h.box.height, h.score,
                h.slice);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int scenes = 10;
  std::uint64_t first_seed = 5000;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--scenes") == 0) {
      scenes = std::atoi(argv[i + 1]);
    } else if (std::strcmp(argv[i], "--first-seed") == 0) {
      first_seed = std::strtoull(argv[i + 1], nullptr, 10);
    } else {
      std::fprintf(stderr, "usage: head_fingerprint [--scenes N] [--first-seed S]\n");
      return 2;
    }
  }
  const std::filesystem::path root(HEADLOC_SOURCE_DIR);
  SyntheticTextures tex = load_synthetic_textures(root / "data/faces");
  add_procedural_textures(tex);
  const HeadLibrary lib = load_head_library(root / "data/heads");
  const SkinModel skin_model = read_skin_model(root / "models/skin_default.yml");
  for (WorkcellDomain dom : {WorkcellDomain::kTrain, WorkcellDomain::kTest}) {
    const WorkcellDomainSpec spec = workcell_domain(dom);
    for (int k = 0; k < scenes; ++k) {
      const std::uint64_t seed = first_seed + static_cast<std::uint64_t>(k);
      const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib);
      const SyntheticScene scene = render_scene(ws.options, tex);
      LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
      po.disparity.max_disparity = max_disparity_for_rig(scene.rig, 0.8);
      po.head.same_person_radius_m = 0;
      std::printf("== domain %d scene %d seed %llu\n", static_cast<int>(dom), k,
                  static_cast<unsigned long long>(seed));
      LocatePipeline pipeline(scene.rig, skin_model, po);
      const LocateResult& pr = pipeline.run(scene.left, scene.right);
      print_result("pipeline", pr.heads);
      DisparityEngine engine(po.disparity);
      const DisparityResult& dr = engine.compute(scene.left, scene.right);
      cv::Mat mask;
      SkinClassifier(skin_model, po.skin).classify(scene.left, mask);
      HeadLocatorOptions ho = head_options_for(po.head, po.disparity);
      const auto run = [&](const char* what, const HeadLocatorOptions& o) {
        const HeadLocator locator(scene.rig, o);
        print_result(what, locator.locate(scene.left, dr.disparity, mask, scene.right, dr.valid));
      };
      run("monitor", ho);
      HeadLocatorOptions keep = ho;
      keep.keep_rejected = true;
      run("keep_rejected", keep);
      HeadLocatorOptions cuts = ho;
      cuts.decision = HeadDecision::kHandCuts;
      cuts.keep_rejected = true;
      run("hand_cuts", cuts);
    }
  }
  return 0;
}
