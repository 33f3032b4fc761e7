// Synthetic stereo scenes for tests and benchmarks: a rectified stereo rig looking down at a floor
// with walls, boxes, posters and people, rendered in BOTH views by ray casting, so that the pair is
// geometrically consistent (same rows, disparity = f B / Z exactly) and the ground truth is exact.
//
// World frame: z up, floor z = 0, the left camera's foot at the origin, the camera looking along
// +y, tilted down by tilt_rad. The left camera sits at (0, 0, camera_height_m); the right camera at
// (baseline_m, 0, camera_height_m) with the same orientation (an ideal rectified pair).
// All ground truth is given in the left rectified camera frame (x right, y down, z forward), as
// every headloc output is.
//
// Surfaces wear real photos (data/faces/): floor, walls, boxes and clothes are tiled with the
// non-face photos of textures/, each head wears a face photo of heads/ on its front (orthographic
// projection onto the ellipsoid, so it looks like the photo when seen frontally) and hair colour
// on its back; posters are flat boards with a face photo (heads/) or a group photo (posters/).
//
// Mesh heads (SyntheticPerson::head_mesh, head_mesh.h: any OBJ, e.g. ICT FaceKit's) are drawn by a
// z-buffer rasteriser into both views after the ray casting, against the ray-cast depth, with the
// same directional light + ambient shading; skin albedo per person (skin_bgr), hair on the upper
// and back part of the skull, optional cap or hard hat. Articulated bodies (SyntheticPose other
// than kClassic) are cylinders between joints. workcell_scene.h draws whole scenes of these.
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/testing/head_mesh.h"

namespace headloc {

// Body poses. kClassic is the original body (a standing column, or seated when
// SyntheticPerson::sitting is set) whose height_m is the top of the head; the others are
// articulated bodies (cylinders and boxes) whose height_m is the standing stature, the pose
// deciding where the head ends up (a kneeling adult's head is at about 0.75 of the stature).
enum class SyntheticPose {
  kClassic,
  kStanding,
  kWalking,
  kSitting,
  kCrouching,
  kKneeling,
  kBending,     // bending forward over a table (torso about 60 degrees forward)
  kReachingUp,  // both arms above the head
  kCarrying,    // a box held in front of the chest
};
const char* to_string(SyntheticPose pose);

enum class SyntheticHeadwear { kNone, kCap, kHardHat };

struct SyntheticPerson {
  cv::Point2d floor_xy_m{0.0, 3.0};  // feet position on the floor (world x, y), metres
  double height_m = 1.75;  // top of the head above the floor, metres; 0.9..2.2 (sitting: ~1.2-1.4)
  bool sitting = false;    // sitting on a stool (seat 0.45 m) instead of standing
  double yaw_rad = 0.0;    // 0 = facing the camera (towards the camera's foot); -pi..pi
  double head_width_m = 0.18;    // ellipsoid width, metres; 0.12..0.25
  double head_height_m = 0.235;  // ellipsoid height, metres; 0.16..0.30
  double head_depth_m = 0.21;    // ellipsoid front-to-back, metres; 0.12..0.28
  int face_index = 0;            // which photo of heads/ (taken modulo their number); >= 0
  int clothes_index = 0;         // which photo of textures/ the clothes are tiled with; >= 0
  cv::Vec3b clothes_tint{90, 110, 160};  // BGR multiplier/255 applied to the clothes photo
  cv::Vec3b hair_bgr{30, 40, 55};        // hair colour on the back of the head
  // Articulated bodies and mesh heads (the defaults keep the original person):
  SyntheticPose pose = SyntheticPose::kClassic;  // see SyntheticPose (what height_m means)
  // Index into SyntheticSceneOptions::head_meshes: a mesh head (scaled so that crown to chin is
  // head_height_m; head_width_m and head_depth_m then do not apply); -1: the ellipsoid head.
  int head_mesh = -1;
  cv::Vec3b skin_bgr{0, 0, 0};  // skin albedo of a mesh head, neck and hands; 0,0,0: the mean
                                // colour of the face photo (as the ellipsoid head)
  bool hair = true;             // hair (hair_bgr) on the upper and back part of a mesh skull
  SyntheticHeadwear headwear = SyntheticHeadwear::kNone;  // on a mesh head
  cv::Vec3b headwear_bgr{30, 190, 235};                   // BGR of the cap or hard hat
  double head_pitch_rad = 0.0;  // extra head pitch, radians (+ looks down); -0.8..0.8
  // Head rotation relative to the body (pose training, issue 13): the head turns by head_yaw_rad
  // about the body's vertical (+ towards the person's left, as yaw_rad), then pitches (above)
  // about its own lateral axis, then rolls by head_roll_rad about its own forward axis (+ tilts
  // the crown towards the person's right shoulder): rot = body * Rz(yaw) * Rx(pitch) * Ry(roll).
  double head_yaw_rad = 0.0;      // radians; -1.6..1.6
  double head_roll_rad = 0.0;     // radians; -0.8..0.8
  std::uint64_t albedo_seed = 0;  // per vertex skin and hair variation of a mesh head
  // kCarrying: the box and the hands held this much higher than at the chest (0.3: in front of
  // the face), metres; 0..0.6.
  double carried_box_lift_m = 0.0;
};

// A flat rectangular board standing vertically (a poster, a screen): the hard negative.
struct SyntheticPoster {
  cv::Point2d floor_xy_m{1.0, 4.0};  // centre of the board's base on the floor, metres
  double bottom_m = 1.2;             // lower edge above the floor, metres; >= 0
  double width_m = 0.30;             // metres; 0.05..5
  double height_m = 0.40;            // metres; 0.05..5
  double yaw_rad = 0.0;              // 0 = the picture faces the camera's foot; -pi..pi
  bool group_photo = false;  // true: a photo of posters/ (many small faces); false: a head photo
  int image_index = 0;       // which photo (modulo their number); >= 0
  // Commissioning targets (a chessboard on the floor, an ArUco marker at the robot base):
  cv::Mat picture;    // 8-bit BGR shown instead of the photo when not empty (mapped onto the board
                      // face, its top row along the board's top edge)
  bool flat = false;  // lying on the floor, picture up, instead of standing: floor_xy_m is then
                      // the board's centre, bottom_m its underside's height, its top edge away
                      // from the camera (yaw_rad 0) or turned by yaw_rad about the vertical
  double thickness_m = 0.02;  // the board's thickness, metres; 0.001..0.2
};

// A box on the floor (a machine, a cabinet).
struct SyntheticBox {
  cv::Point2d floor_xy_m{-1.0, 3.5};  // centre of its footprint, metres
  cv::Vec3d size_m{0.6, 0.6, 0.9};    // width (x), depth (y), height (z), metres; each 0.01..20
  double yaw_rad = 0.0;               // rotation about z, radians
  int texture_index = 0;              // which photo of textures/; >= 0
  bool shelf = false;     // an open shelf (back board, sides, planks) instead of a solid block; its
                          // open side faces -y (towards the camera's foot when yaw_rad = 0)
  double bottom_m = 0.0;  // a solid block's underside above the floor, metres (a beam, a hanging
                          // bar); 0..10; a shelf stands on the floor (0)
};

struct SyntheticSceneOptions {
  cv::Size image_size{640, 480};        // pixels; each side 16..4096
  double focal_px = 480.0;              // rectified focal length, pixels; > 0
  double baseline_m = 0.12;             // metres; 0.01..2
  double camera_height_m = 2.4;         // left camera above the floor, metres; 0.3..10
  double tilt_rad = 0.35;               // camera pitch below the horizontal, radians; 0..1.4
  double room_depth_m = 8.0;            // back wall at world y = this, metres; 1..100
  double room_half_width_m = 4.0;       // side walls at world x = +-this, metres; 0.5..100
  double texture_tile_m = 1.2;          // side of one tiled photo on floor and walls, metres; > 0
  int floor_texture = 0;                // photos of textures/ (modulo their number) on the floor,
  int back_wall_texture = 1;            // the back wall
  int side_wall_texture = 2;            // and the side walls; >= 0
  double noise_sigma = 1.5;             // Gaussian sensor noise per view, grey levels; 0..50
  double light_ambient = 0.75;          // shading: ambient + (1 - ambient) * max(0, n.l); 0..1
  cv::Vec3d light_dir{0.3, -0.6, 1.0};  // towards the directional light, world; not zero
  double brightness = 1.0;              // scales every colour (dim and bright cells); 0.05..4
  std::vector<std::shared_ptr<const HeadMesh>> head_meshes;  // for SyntheticPerson::head_mesh
  std::vector<SyntheticPerson> people;
  std::vector<SyntheticPoster> posters;
  std::vector<SyntheticBox> boxes;
  std::uint64_t seed = 1;  // sensor noise seed
  // Also keep the shaded views before the sensor noise (SyntheticScene::left_noise_free), so that
  // the same ideal frame can be finished again with other noise (add_sensor_noise).
  bool keep_noise_free = false;
  int threads = 2;  // rows rendered in parallel by this many threads; 1..64

  // Throws OptionError naming the field (people[2].height_m = ...) and the value.
  void validate() const;
};

// Labels of the object each left pixel shows: kind in the high byte, index in the low byte.
enum class SyntheticLabel : std::uint16_t {
  kFloor = 1,
  kWall = 2,
  kBox = 3,
  kPoster = 4,
  kHead = 5,
  kNeck = 6,
  kBody = 7,
  kHand = 8,
};
inline std::uint16_t make_label(SyntheticLabel kind, int index) {
  return static_cast<std::uint16_t>((static_cast<int>(kind) << 8) | (index & 0xff));
}
inline SyntheticLabel label_kind(std::uint16_t label) {
  return static_cast<SyntheticLabel>(label >> 8);
}
inline int label_index(std::uint16_t label) { return label & 0xff; }

struct SyntheticHead {
  int person = 0;            // index into options.people
  cv::Vec3d center_left;     // ellipsoid centre, left rectified frame, metres
  cv::Rect box_left;         // bounding box of the projected ellipsoid, left pixels (clipped)
  int visible_pixels = 0;    // pixels of the left image showing this head
  int projected_pixels = 0;  // pixels the head would cover without occlusion (inside the image)
  double visible_fraction = 0.0;  // visible_pixels / projected_pixels, 0..1
  bool in_image = false;          // the centre projects inside the image
};
std::ostream& operator<<(std::ostream& os, const SyntheticHead& head);

struct SyntheticPosterTruth {
  int poster = 0;     // index into options.posters
  cv::Rect box_left;  // bounding box of the visible board, left pixels (empty if unseen)
  int visible_pixels = 0;
  cv::Vec3d center_left;  // centre of the picture face, left rectified frame, metres
};

struct SyntheticScene {
  Rig rig;              // rectified rig, with floor_plane and camera_height filled
  cv::Mat left, right;  // 8-bit BGR, rectified
  cv::Mat disparity;    // CV_32FC1 true left disparity f B / Z, pixels (+inf where no surface)
  cv::Mat depth;        // CV_32FC1 true Z of the left view, metres (+inf where no surface)
  cv::Mat labels;       // CV_16UC1 make_label(kind, index) per left pixel, 0 = nothing
  std::vector<SyntheticHead> heads;           // one per person, visible or not
  std::vector<SyntheticPosterTruth> posters;  // one per poster
  // With options.keep_noise_free: the views before the sensor noise (CV_32FC3); else empty.
  cv::Mat left_noise_free, right_noise_free;
  double render_ms = 0.0;
};

// The renderer's sensor noise: Gaussian noise of sigma grey levels drawn from cv::RNG(seed), the
// left view's first, added to both float views, which are then converted to 8 bits. render_scene
// finishes every scene with it (options.noise_sigma, options.seed), so noise-free views finished
// here with the scene's sigma and seed give its left and right images exactly.
void add_sensor_noise(const cv::Mat& left_f, const cv::Mat& right_f, double sigma,
                      std::uint64_t seed, cv::Mat& left, cv::Mat& right);

// The photos the renderer tiles and maps; load once, render many scenes.
struct SyntheticTextures {
  std::vector<cv::Mat> heads;     // 8-bit BGR face photos
  std::vector<cv::Mat> posters;   // 8-bit BGR group photos
  std::vector<cv::Mat> surfaces;  // 8-bit BGR non-face photos
};

// Loads dir/heads/*.jpg, dir/posters/*.jpg and dir/textures/*.jpg (sorted by name). Throws
// FileError naming the folder if one is missing or holds no image.
SyntheticTextures load_synthetic_textures(const std::filesystem::path& dir);

// Renders both views and the ground truth. Throws OptionError on invalid options.
SyntheticScene render_scene(const SyntheticSceneOptions& options,
                            const SyntheticTextures& textures);

// The floor distance from floor_xy_m (world x, y) to the nearest point of person's body: every part
// add_person builds (head, neck, torso, limbs, hands, a carried box, a stool), projected onto the
// floor, its surfaces sampled every ~6 degrees (mesh heads: every vertex). This is what a zone
// must answer to (ISO 13855 measures the nearest body part), not the feet's position: a standing
// adult's shoulders and hands reach about 0.2-0.25 m from the point between the feet, a bending
// one's head 0.5 m. o supplies head_meshes; texture photos are only referenced.
double person_floor_distance(const SyntheticPerson& person, cv::Point2d floor_xy_m,
                             const SyntheticSceneOptions& o, const SyntheticTextures& textures);

// The share of head `head`'s visible left pixels that the right camera sees too: true disparity d
// at most u - radius_px at column u (a block matcher of that window radius searches no further
// there); 0 for a head without visible pixels.
double right_camera_share(const SyntheticScene& scene, int head, int radius_px);

// The static part of a scene rendered once (floor, walls, the boxes and posters of the options it
// was made from, with their ray-cast colour, depth and labels), for sequences in which only people
// and boxes appended after those move: render_scene with a backdrop ray casts only the pixels the
// moving parts can cover (their bounding spheres' screen boxes) over the cached views, then draws
// the meshes and adds the noise as without it. The images, depth and labels are the same as a full
// render's (the renderer has no shadows), up to exact depth ties (tested).
struct SyntheticBackdrop {
  SyntheticSceneOptions options;  // what it was rendered from (people ignored)
  cv::Mat left_f, right_f;        // CV_32FC3 shaded colour before noise
  cv::Mat left_depth, right_depth, labels;
};
// Renders options without its people. Throws OptionError on invalid options.
SyntheticBackdrop render_backdrop(const SyntheticSceneOptions& options,
                                  const SyntheticTextures& textures);
// As render_scene(options, textures), reusing the backdrop. Throws Error when options does not
// extend the backdrop's (other camera, room, textures, lighting, posters, or boxes that do not
// start with the backdrop's).
SyntheticScene render_scene(const SyntheticSceneOptions& options, const SyntheticTextures& textures,
                            const SyntheticBackdrop& backdrop);

// The static surfaces of a scene (floor, walls, boxes, shelves, posters; no people), for the
// visibility truth of the coverage map (lib/monitor coverage.h): is the straight segment from a
// camera's centre to a point free of them? Points in the left rectified frame, metres; the left
// camera's centre is the origin, the right camera's (baseline_m, 0, 0).
class SyntheticStaticGeometry {
 public:
  // Throws OptionError on invalid options (textures: only referenced while building).
  SyntheticStaticGeometry(const SyntheticSceneOptions& options, const SyntheticTextures& textures);
  ~SyntheticStaticGeometry();
  SyntheticStaticGeometry(SyntheticStaticGeometry&&) noexcept;
  SyntheticStaticGeometry& operator=(SyntheticStaticGeometry&&) noexcept;
  // True when no static surface crosses the segment from a_left to b_left short of b_left by more
  // than eps_m (a point on a surface is visible, one inside a box is not).
  bool segment_clear(const cv::Vec3d& a_left, const cv::Vec3d& b_left, double eps_m = 1e-4) const;
  bool visible_from_left(const cv::Vec3d& p_left) const;
  bool visible_from_right(const cv::Vec3d& p_left) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Options for random scenes as the head-localization evaluation uses them.
struct RandomSceneOptions {
  int min_people = 1, max_people = 3;  // people per scene; 0..8, min <= max
  double min_head_depth_m = 1.0;       // head centre depth Z range, metres; > 0
  double max_head_depth_m = 4.5;
  double max_yaw_rad = 1.0472;           // |yaw| <= this (60 degrees); 0..pi
  double sitting_probability = 0.3;      // 0..1
  int min_posters = 0, max_posters = 2;  // face posters per scene; 0..8
  int min_boxes = 0, max_boxes = 2;      // boxes per scene; 0..8
  SyntheticSceneOptions base;            // camera, room and noise; people etc. replaced

  void validate() const;
};

// Draws a random scene (fixed by seed): people placed where their whole head is in view and their
// feet at least 0.6 m apart, posters at head height facing the camera, boxes away from people.
SyntheticSceneOptions random_scene_options(const RandomSceneOptions& options, std::uint64_t seed,
                                           const SyntheticTextures& textures);

}  // namespace headloc
