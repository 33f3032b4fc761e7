// Internals of the synthetic-scene renderer, shared by its source files (not installed): the
// ray-cast primitives (floor, walls, boxes, bodies, ellipsoid heads), the cameras, and the
// z-buffer rasteriser for meshes (heads, caps, hard hats).
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/head_mesh.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc::render {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

enum class Shape { kBox, kEllipsoid, kCylinder };
enum class Material { kTiled, kFace, kPicture, kSolid };

// One surface of the scene, in a local frame: p_local = rot^T (p_world - center).
struct Primitive {
  Shape shape = Shape::kBox;
  cv::Vec3d center;
  cv::Matx33d rot = cv::Matx33d::eye();  // world from local
  cv::Vec3d half;  // box half extents; ellipsoid radii; cylinder (rx, ry, half height along z)
  double bound_radius = 0.0;
  std::uint16_t label = 0;
  Material material = Material::kSolid;
  const cv::Mat* image = nullptr;  // texture, face or picture photo
  cv::Vec3f tint{1.f, 1.f, 1.f};   // multiplier for kTiled; colour (BGR 0..255) for kSolid and hair
  double tile_m = 1.0;
  cv::Vec3d tex_offset;  // tiling offset, metres
};

inline cv::Vec3d to_local(const Primitive& s, const cv::Vec3d& v) { return s.rot.t() * v; }
inline cv::Vec3d to_world_dir(const Primitive& s, const cv::Vec3d& v) { return s.rot * v; }

// Rotation about z by yaw (the person's or the box's heading).
cv::Matx33d rot_z(double yaw);
// Rotation about x that tips local +z towards +y by pitch (leaning forward).
cv::Matx33d rot_pitch_forward(double pitch);
// A rotation whose third column is the unit vector axis.
cv::Matx33d rot_to_axis(const cv::Vec3d& axis);

Primitive make_prim(Shape shape, const cv::Vec3d& center, double yaw, const cv::Vec3d& half,
                    std::uint16_t label);
Primitive make_prim_rot(Shape shape, const cv::Vec3d& center, const cv::Matx33d& rot,
                        const cv::Vec3d& half, std::uint16_t label);
// A cylinder from a to b (world) of radii (rx, ry) around its axis.
Primitive make_limb(const cv::Vec3d& a, const cv::Vec3d& b, double rx, double ry,
                    std::uint16_t label);
Primitive tiled(Primitive s, const cv::Mat& image, const cv::Vec3f& tint, double tile,
                const cv::Vec3d& offset);
Primitive solid(Primitive s, const cv::Vec3f& colour);

// Ray (o, d) in the local frame against the primitive; true with t > eps of the first hit.
bool intersect_local(const Primitive& s, const cv::Vec3d& o, const cv::Vec3d& d, double& t_out,
                     cv::Vec3d& n_out);

struct Camera {
  cv::Vec3d center;                // world
  cv::Vec3d right, down, forward;  // world directions of the camera axes
  double f, cx, cy;
  cv::Vec3d ray(double u, double v) const {
    return cv::normalize(forward + ((u - cx) / f) * right + ((v - cy) / f) * down);
  }
};
Camera make_camera(const SyntheticSceneOptions& o, double x_offset);
cv::Vec3d world_to_left(const Camera& c, const cv::Vec3d& p);
cv::Vec3d left_to_world(const Camera& c, const cv::Vec3d& p);

struct Lighting {
  cv::Vec3d dir;  // unit vector towards the light, world
  double ambient = 0.75;
  double gain = 1.0;  // scene brightness (dim and bright cells)
};
Lighting lighting_of(const SyntheticSceneOptions& o);

// The distance t along the unit ray (o, d), world, to the first primitive hit with t < t_max;
// t_max when none is.
double first_hit(const std::vector<Primitive>& prims, const cv::Vec3d& o, const cv::Vec3d& d,
                 double t_max = kInf);

// Ray casts rows [row0, row1) of one view: colour (CV_32FC3), depth Z (CV_32FC1) and labels
// (CV_16UC1, may be null).
void ray_cast_rows(const std::vector<Primitive>& prims, const Camera& cam, const Lighting& light,
                   int row0, int row1, cv::Mat& colour, cv::Mat& depth, cv::Mat* labels);

// Ray casts the pixels of area against prims over what colour, depth and labels already hold (a
// cached static scene): a pixel changes only where one of prims is nearer than its depth. The
// result equals ray casting everything at once (no shadows), up to exact ties.
void ray_cast_over(const std::vector<Primitive>& prims, const Camera& cam, const Lighting& light,
                   const cv::Rect& area, cv::Mat& colour, cv::Mat& depth, cv::Mat* labels);
// The pixels prims[first..] can cover in the view (their bounding spheres, with a pixel to spare;
// the whole image when one reaches behind the camera; empty when there is none).
cv::Rect screen_bound(const std::vector<Primitive>& prims, std::size_t first, const Camera& cam,
                      cv::Size size);

// A mesh placed in the world: p_world = origin + rot (scale p_mesh).
struct MeshInstance {
  std::shared_ptr<const HeadMesh> mesh;
  cv::Matx33d rot = cv::Matx33d::eye();
  cv::Vec3d origin;
  double scale = 1.0;
  std::vector<cv::Vec3f> albedo;  // per vertex BGR 0..255 (used when not textured)
  bool use_texture = false;
  std::uint16_t label = 0;       // triangles above neck_z
  std::uint16_t neck_label = 0;  // triangles whose centroid is below neck_z (head frame)
  float neck_z = -1e9f;
  int person = -1;  // the person whose head this is (-1: none; caps and hats count as the head)
};

struct RasterTarget {
  cv::Mat* colour = nullptr;  // CV_32FC3 or null (then only depth and labels)
  cv::Mat* depth = nullptr;   // CV_32FC1 Z buffer, required
  cv::Mat* labels = nullptr;  // CV_16UC1 or null
};
// Draws every triangle with perspective-correct interpolation, a depth test against the buffer,
// smooth normals and the same shading as the ray caster.
void raster_mesh(const MeshInstance& inst, const Camera& cam, const Lighting& light,
                 const RasterTarget& target);

// Bilinear lookup with wrap-around (tiling) or clamping.
cv::Vec3f sample(const cv::Mat& image, double u, double v, bool wrap);

}  // namespace headloc::render
