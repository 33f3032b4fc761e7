// What the tests that render scenes (lib/testing) share: the face photos, a fresh temporary
// folder, the two cameras they render with, and the head centre of a person standing at a floor
// point (a hazard "at head height"). Header-only; each test program loads the photos once.
#pragma once

#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"
#include "temp_dir.h"

namespace headloc::testing_scenes {

// data/faces of the source tree, loaded once per test program.
inline const SyntheticTextures& face_textures() {
  static const SyntheticTextures t =
      load_synthetic_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
  return t;
}

// data/faces with the procedural surfaces (load_workcell_textures), loaded once per test program:
// what workcell scenes and pose views render with.
inline const SyntheticTextures& workcell_textures() {
  static const SyntheticTextures t =
      load_workcell_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
  return t;
}

// data/heads (the bundled ICT FaceKit head meshes), loaded once per test program.
inline const HeadLibrary& bundled_heads() {
  static const HeadLibrary h =
      load_head_library(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/heads");
  return h;
}

// <temp>/<prefix>_<name>_<pid>, empty (removed first if it was there), removed when the test
// program ends (temp_dir.h).
inline std::filesystem::path fresh_temp_dir(const std::string& prefix, const std::string& name) {
  return test::process_temp_dir(prefix + "_" + name);
}

// The small camera of the walk-in tests: 320x240, f 240 px, the renderer's default mounting;
// quick to render (also under ASan).
inline SyntheticSceneOptions walk_camera() {
  SyntheticSceneOptions o;
  o.image_size = {320, 240};
  o.focal_px = 240;
  o.threads = 2;
  return o;
}

// The camera of issue 15 (commissioning, coverage): 640x480, f 560 px, baseline 0.12 m, 2.2 m
// high, pitched down 25 degrees, sensor noise sigma 1.
inline SyntheticSceneOptions workcell_camera() {
  SyntheticSceneOptions o;
  o.image_size = {640, 480};
  o.focal_px = 560;
  o.baseline_m = 0.12;
  o.camera_height_m = 2.2;
  o.tilt_rad = 25.0 * CV_PI / 180.0;
  o.noise_sigma = 1.0;
  o.threads = 2;
  return o;
}

// The head centre (left rectified frame, metres) of a person whose feet are at floor_xy_m in the
// scene o (its people replaced by that one).
inline cv::Vec3d head_centre_at(SyntheticSceneOptions o, const cv::Point2d& floor_xy_m) {
  SyntheticPerson person;
  person.floor_xy_m = floor_xy_m;
  o.people = {person};
  return render_scene(o, face_textures()).heads[0].center_left;
}

}  // namespace headloc::testing_scenes
