// One workcell stereo scene to a folder (`monitor-make-scene`, issue 13 / issue 11 item 1): a
// person placed so that its head centre lands where asked (depth and lateral offset in the left
// rectified frame), its head turned to a given yaw, pitch and roll, wearing any head mesh (an
// ICT FaceKit mix by default, or a scanned head read by load_head_mesh), rendered by
// render_scene, and written with its ground truth.
//
// Head pose angles follow ../shared/DESIGN.md (and lib/pose): relative to a reference frame at
// the head centre whose forward axis y points from the head to the left camera centre, z is the
// world's up made orthogonal to it and x = y x z (the person's right when facing the camera);
// world_from_head = reference * Rz(yaw) Rx(pitch) Ry(roll). Yaw + turns the face towards the
// person's left (the image's right for a person facing the camera), pitch + looks up, roll +
// tilts the crown towards the person's right shoulder. Degrees in every option and file.
//
// Folder (write_scene_folder): left.png, right.png (8-bit BGR, rectified), rig.yml (with the
// floor plane and camera height), disparity.pfm (the exact disparity f B / Z of the left view,
// +inf where nothing is), truth.json (format below, read_scene_truth) and truth.csv (the columns
// head_eval --write-scenes writes: person,x,y,z,box_left,box_top,box_width,box_height,
// visible_fraction). docs/file-formats.md, "Scene truth".
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/head_mesh.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace headloc {

// The pose of person's head in the scene o (DESIGN.md convention above, degrees: yaw, pitch,
// roll) as the renderer draws it (body pose, head rotation and camera all counted).
cv::Vec3d synthetic_head_pose_deg(const SyntheticPerson& person, const SyntheticSceneOptions& o,
                                  const SyntheticTextures& textures);

// Parses a posture name as to_string(SyntheticPose) writes it ("standing", "reaching-up", ...);
// throws OptionError naming option and listing the names.
SyntheticPose parse_synthetic_pose(const std::string& name, const std::string& option);
// "none", "cap" or "hard-hat"; throws OptionError naming option.
SyntheticHeadwear parse_synthetic_headwear(const std::string& name, const std::string& option);

// A head library whose every mix is mesh (neutral and the one identity are mesh): any code that
// mixes identities (SequenceRenderer, render_pose_view with base identity 0) then draws mesh.
HeadLibrary single_head_library(std::shared_ptr<const HeadMesh> mesh);

// load_head_mesh, then a size check that catches a wrong unit: the skull (the mesh within
// head_height_m of its crown) must be 0.08..0.40 m wide and deep. The OptionError names the file,
// the size and the --mesh-unit-m that would make it a head.
std::shared_ptr<const HeadMesh> load_worn_head_mesh(const std::filesystem::path& path,
                                                    const HeadMeshLoadOptions& options);

struct SingleSceneOptions {
  // Mounting (the left camera; the right one baseline_m to its right, an ideal rectified pair).
  cv::Size image_size{640, 480};   // pixels; 64x48..4096x4096
  double camera_height_m = 2.4;    // above the floor, metres; 0.3..10
  double camera_pitch_deg = 20.0;  // below the horizontal, degrees; 0..80
  double focal_px = 480.0;         // rectified focal length, pixels; 50..10000
  double baseline_m = 0.12;        // metres; 0.01..2
  // The person: its head centre at (lateral_m, ., distance_m) in the left rectified frame (the
  // height follows from the posture and stature).
  double distance_m = 2.0;  // head centre depth Z, metres; 0.4..20
  double lateral_m = 0.0;   // head centre x (+ image right), metres; |x| <= distance_m
  double yaw_deg = 0.0;     // head pose (DESIGN.md, see above), degrees; -180..180
  double pitch_deg = 0.0;   // -45..45
  double roll_deg = 0.0;    // -45..45
  // The body's heading: 0 faces the camera's foot, + turns like yaw; unset: the head's yaw (the
  // whole person turned). The head may turn up to 90 degrees from the body.
  std::optional<double> body_yaw_deg;
  SyntheticPose posture = SyntheticPose::kStanding;
  double stature_m = 1.75;  // standing height, metres; 0.9..2.2 (kClassic: top of the head)
  // Crown to chin of the rendered head, metres; 0 = the mesh's own head_height_m (scale 1, the
  // mesh's real size); else 0.12..0.35 (the mesh is scaled to it).
  double head_height_m = 0.0;
  int skin_tone = 4;  // Monk Skin Tone 1..10 (a mesh without texture)
  bool hair = true;   // hair on the upper and back skull (a mesh without texture)
  SyntheticHeadwear headwear = SyntheticHeadwear::kNone;
  std::uint64_t seed = 1;         // room textures, clothes, albedo variation, sensor noise
  bool realistic_sensor = false;  // realistic_sensor_effects(seed) on the pair (sensor_effects.h)
  int threads = 2;                // render threads; 1..64
  // Throws OptionError naming the field (as the command's option, e.g. "--distance-m") and value.
  void validate() const;
};

// The scene of options with mesh on the person: the feet placed (a few fixed-point steps) so
// that the rendered head centre is within 1 mm of the asked point and its pose within 0.01 deg of
// the asked angles. Throws OptionError when the head cannot turn that far from the body, the
// feet would be behind the camera, or the asked point is not reachable.
SyntheticSceneOptions single_scene_options(const SingleSceneOptions& options,
                                           std::shared_ptr<const HeadMesh> mesh,
                                           const SyntheticTextures& textures);

// render_scene(scene, textures), then realistic_sensor_effects(options.seed) on the pair when
// options.realistic_sensor (the truth stays the ideal render's).
SyntheticScene render_single_scene(const SingleSceneOptions& options,
                                   const SyntheticSceneOptions& scene,
                                   const SyntheticTextures& textures);

struct SceneHeadTruth {
  int person = 0;
  cv::Vec3d center_left{0, 0, 0};  // head centre (skull centre of a mesh), left rectified, m
  double depth_m = 0.0;            // center_left z
  double range_m = 0.0;            // |center_left|: distance from the left camera centre
  cv::Vec3d pose_deg{0, 0, 0};     // yaw, pitch, roll (DESIGN.md)
  std::string posture;             // to_string(SyntheticPose)
  cv::Rect box_left;               // projected head box, left pixels (clipped)
  int visible_pixels = 0;
  double visible_fraction = 0.0;
  bool in_image = false;  // the centre projects inside the image
};

struct SceneTruth {
  cv::Size image_size{0, 0};
  double focal_px = 0, baseline_m = 0, camera_height_m = 0, camera_pitch_deg = 0;
  std::string head_mesh;     // the mesh file worn ("" = the default ICT FaceKit mix)
  std::string head_texture;  // its texture ("" = none)
  std::uint64_t seed = 0;
  double render_ms = 0;
  std::vector<SceneHeadTruth> heads;  // one per person
};

// The truth of a rendered scene (o: what it was rendered from).
SceneTruth scene_truth(const SyntheticScene& scene, const SyntheticSceneOptions& o,
                       const SyntheticTextures& textures);

// Writes the folder (see the top); creates it, which must not exist. Throws FileError.
void write_scene_folder(const std::filesystem::path& dir, const SyntheticScene& scene,
                        const SceneTruth& truth);

// truth.json as written above (`format: headloc-scene-truth`, `version: 1`). Throws FileError
// naming the file for an unreadable file, invalid JSON, another format or version, a missing or
// mistyped field.
SceneTruth read_scene_truth(const std::filesystem::path& path);
void write_scene_truth(const std::filesystem::path& path, const SceneTruth& truth);

}  // namespace headloc
