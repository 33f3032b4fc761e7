// monitor-make-scene: renders one workcell stereo scene into a folder (left.png, right.png,
// rig.yml, disparity.pfm, truth.json, truth.csv; lib/testing scene_folder.h): a person whose
// head centre is at --distance-m / --lateral-m in the left rectified frame, turned to
// --yaw-deg / --pitch-deg / --roll-deg (DESIGN.md's convention), wearing an ICT FaceKit mix of
// data/heads or any head mesh (--head-mesh FILE.obj[.gz] [--head-texture IMG]).
//
//   monitor-make-scene --out DIR [--distance-m 2] [--yaw-deg 30] [--head-mesh scan.obj.gz ...]
//
// Prints the truth of the head and the render time; `headloc locate --rig DIR/rig.yml --left
// DIR/left.png --right DIR/right.png ...` runs on the folder as it is.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <random>
#include <string>

#include "common/cli.h"
#include "common/head_mesh_args.h"
#include "headloc/core/error.h"
#include "headloc/core/timer.h"
#include "headloc/testing/scene_folder.h"
#include "headloc/testing/workcell_scene.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

struct Args {
  SingleSceneOptions scene;
  app::HeadMeshArgs mesh;
  std::string out, size = "640x480", posture = "standing", headwear = "none";
  std::string heads = std::string(HEADLOC_SOURCE_DIR) + "/data/heads";
  std::string faces = std::string(HEADLOC_SOURCE_DIR) + "/data/faces";
};

void add_options(app::po::options_description& desc, Args& a) {
  namespace po = app::po;
  SingleSceneOptions& s = a.scene;
  desc.add_options()("out", po::value(&a.out)->required(),
                     "the folder to write (must not exist): left.png, right.png, rig.yml, "
                     "disparity.pfm, truth.json, truth.csv")(
      "size", po::value(&a.size)->default_value(a.size), "image size WIDTHxHEIGHT")(
      "camera-height-m", app::value_with_default(&s.camera_height_m),
      "left camera above the floor, metres (0.3..10)")(
      "camera-pitch-deg", app::value_with_default(&s.camera_pitch_deg),
      "camera pitch below the horizontal, degrees (0..80)")(
      "focal-px", app::value_with_default(&s.focal_px), "rectified focal length, pixels")(
      "baseline-m", app::value_with_default(&s.baseline_m), "stereo baseline, metres (0.01..2)")(
      "distance-m", app::value_with_default(&s.distance_m),
      "head centre depth Z in the left rectified frame, metres (0.4..20)")(
      "lateral-m", app::value_with_default(&s.lateral_m),
      "head centre x in the left rectified frame (+ image right), metres")(
      "yaw-deg", app::value_with_default(&s.yaw_deg),
      "head yaw from the head-to-camera direction (+ towards image right for a person facing "
      "the camera; 180 = back to the camera), degrees")(
      "pitch-deg", app::value_with_default(&s.pitch_deg),
      "head pitch from the head-to-camera direction (+ looking up), degrees (-45..45)")(
      "roll-deg", app::value_with_default(&s.roll_deg),
      "head roll (+ crown towards the person's right shoulder), degrees (-45..45)")(
      "body-yaw-deg", po::value<double>(),
      "the body's heading (0 faces the camera's foot, + as yaw); default: the head's yaw (the "
      "head may turn up to 90 deg from the body)")(
      "posture", po::value(&a.posture)->default_value(a.posture),
      "standing, walking, sitting, crouching, kneeling, bending, reaching-up, carrying, classic")(
      "stature-m", app::value_with_default(&s.stature_m), "standing height, metres (0.9..2.2)")(
      "skin-tone", po::value(&s.skin_tone)->default_value(s.skin_tone),
      "Monk Skin Tone 1..10 of an untextured head")("no-hair", "no hair on an untextured head")(
      "headwear", po::value(&a.headwear)->default_value(a.headwear), "none, cap or hard-hat")(
      "seed", po::value(&s.seed)->default_value(s.seed),
      "room textures, clothes, the default head's identity mix, noise")(
      "realistic",
      "pass the pair through a webcam-strength camera chain (lens and rig error, noise, Bayer, "
      "JPEG; lib/testing sensor_effects.h)")(
      "threads", po::value(&s.threads)->default_value(s.threads), "render threads")(
      "heads", po::value(&a.heads)->default_value(a.heads),
      "ICT FaceKit meshes mixed for the default head (without --head-mesh)")(
      "faces", po::value(&a.faces)->default_value(a.faces), "scene photos (data/faces)");
  app::add_head_mesh_options(desc, a.mesh);
}

// The default head: every identity of the folder mixed with N(0, 0.8) weights drawn from seed.
std::shared_ptr<const HeadMesh> default_head(const std::string& dir, std::uint64_t seed) {
  const HeadLibrary lib = load_head_library(dir);
  std::mt19937_64 rng(seed * 4049 + 3);
  std::vector<const HeadMesh*> ids;
  std::vector<double> w;
  for (const auto& id : lib.identities) {
    ids.push_back(id.get());
    w.push_back(std::normal_distribution<double>(0.0, 0.8)(rng));
  }
  return std::make_shared<const HeadMesh>(mix_head_meshes(*lib.neutral, ids, w));
}

int run(int argc, char** argv) {
  Args a;
  app::po::options_description desc("options");
  add_options(desc, a);
  app::po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, "monitor-make-scene --out DIR [options]")) {
    return app::kExitSuccess;
  }
  if (fs::exists(a.out)) throw OptionError("--out " + a.out + " exists: give a new folder");
  char tail = 0;
  if (std::sscanf(a.size.c_str(), "%dx%d%c", &a.scene.image_size.width, &a.scene.image_size.height,
                  &tail) != 2) {
    throw OptionError("--size '" + a.size + "': expected WIDTHxHEIGHT");
  }
  if (vm.count("body-yaw-deg")) a.scene.body_yaw_deg = vm["body-yaw-deg"].as<double>();
  a.scene.posture = parse_synthetic_pose(a.posture, "--posture");
  a.scene.headwear = parse_synthetic_headwear(a.headwear, "--headwear");
  a.scene.hair = vm.count("no-hair") == 0;
  a.scene.validate();
  std::shared_ptr<const HeadMesh> mesh = app::load_head_mesh_arg(a.mesh, vm);
  if (!mesh) mesh = default_head(a.heads, a.scene.seed);
  SyntheticTextures tex = load_synthetic_textures(a.faces);
  add_procedural_textures(tex);
  const Stopwatch watch;
  const SyntheticSceneOptions s = single_scene_options(a.scene, mesh, tex);
  const double place_ms = watch.elapsed_ms();
  const SyntheticScene scene = render_single_scene(a.scene, s, tex);
  SceneTruth truth = scene_truth(scene, s, tex);
  truth.head_mesh = a.mesh.mesh;
  truth.head_texture = a.mesh.texture;
  write_scene_folder(a.out, scene, truth);
  const SceneHeadTruth& h = truth.heads.at(0);
  std::printf(
      "wrote %s\nhead: centre [%.4f, %.4f, %.4f] m, range %.4f m, yaw %.2f pitch %.2f roll %.2f "
      "deg, box [%d, %d, %d, %d], %d px visible (%.0f%%)%s\n",
      a.out.c_str(), h.center_left[0], h.center_left[1], h.center_left[2], h.range_m, h.pose_deg[0],
      h.pose_deg[1], h.pose_deg[2], h.box_left.x, h.box_left.y, h.box_left.width, h.box_left.height,
      h.visible_pixels, 100 * h.visible_fraction,
      h.in_image ? "" : " (the centre is outside the image)");
  std::fprintf(stderr, "placed in %.1f ms, rendered in %.1f ms (both views and the truth)\n",
               place_ms, scene.render_ms);
  if (h.visible_pixels == 0) std::fprintf(stderr, "warning: the head is not visible\n");
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return app::run_main("monitor-make-scene", [&] { return run(argc, argv); });
}
