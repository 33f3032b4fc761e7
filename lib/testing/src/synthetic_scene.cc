#include "headloc/testing/synthetic_scene.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <limits>
#include <optional>
#include <ostream>
#include <random>
#include <string>
#include <thread>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"
#include "people_internal.h"

namespace headloc {
namespace {

using render::Camera;
using render::kInf;
using render::kPi;
using render::Primitive;
using render::SceneParts;
using render::Shape;

std::string str(double v) { return fixed(v, 6); }

std::vector<cv::Mat> load_folder(const std::filesystem::path& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw FileError(dir, "no such folder of synthetic-scene photos");
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string ext = e.path().extension().string();
    if (ext == ".jpg" || ext == ".png") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  if (files.empty()) throw FileError(dir, "holds no .jpg or .png photo");
  std::vector<cv::Mat> images;
  images.reserve(files.size());
  for (const auto& f : files) images.push_back(load_image(f, ImageMode::kColor));
  return images;
}

// A poster's board: local x along its width, local +y out of the picture face, local +z towards
// the picture's top edge (the material maps the photo onto the +y face).
Primitive poster_primitive(const SyntheticPoster& p, int index) {
  const std::uint16_t label = make_label(SyntheticLabel::kPoster, index);
  const cv::Vec3d half(p.width_m / 2, p.thickness_m / 2, p.height_m / 2);
  if (!p.flat) {
    return render::make_prim(Shape::kBox,
                             {p.floor_xy_m.x, p.floor_xy_m.y, p.bottom_m + p.height_m / 2},
                             render::facing_alpha(p.floor_xy_m, p.yaw_rad), half, label);
  }
  // Lying down: the face up (local y -> world z), the top edge away (local z -> world y), so
  // local x -> world -x (right-handed); then turned by yaw about the vertical.
  const cv::Matx33d flat_rot(-1, 0, 0, 0, 0, 1, 0, 1, 0);
  return render::make_prim_rot(Shape::kBox,
                               {p.floor_xy_m.x, p.floor_xy_m.y, p.bottom_m + p.thickness_m / 2},
                               render::rot_z(p.yaw_rad) * flat_rot, half, label);
}

// Boxes [first, last) of o (labelled by their index in o.boxes).
void add_boxes(const SyntheticSceneOptions& o, const SyntheticTextures& tex, size_t first,
               size_t last, SceneParts& parts) {
  using render::make_prim;
  using render::tiled;
  auto& prims = parts.prims;
  const auto& surf = tex.surfaces;
  for (size_t i = first; i < last; ++i) {
    const SyntheticBox& b = o.boxes[i];
    const cv::Mat& image = surf[static_cast<size_t>(b.texture_index) % surf.size()];
    const std::uint16_t label = make_label(SyntheticLabel::kBox, static_cast<int>(i));
    if (!b.shelf) {
      prims.push_back(tiled(
          make_prim(Shape::kBox, {b.floor_xy_m.x, b.floor_xy_m.y, b.bottom_m + b.size_m[2] / 2},
                    b.yaw_rad, b.size_m * 0.5, label),
          image, {1, 1, 1}, 0.7, {0, 0, 0}));
      continue;
    }
    // An open shelf: back board, two sides, a plank every 0.4 m; local +y is the back.
    const cv::Matx33d r = render::rot_z(b.yaw_rad);
    const cv::Vec3d base(b.floor_xy_m.x, b.floor_xy_m.y, 0);
    const auto part = [&](const cv::Vec3d& c, const cv::Vec3d& half, const cv::Vec3f& tint) {
      prims.push_back(tiled(make_prim(Shape::kBox, base + r * c, b.yaw_rad, half, label), image,
                            tint, 0.7, {0.1 * static_cast<double>(i), 0, 0}));
    };
    const cv::Vec3d s = b.size_m * 0.5;
    part({0, s[1] - 0.01, s[2]}, {s[0], 0.01, s[2]}, {0.8f, 0.8f, 0.8f});
    for (double x : {-s[0] + 0.015, s[0] - 0.015})
      part({x, 0, s[2]}, {0.015, s[1], s[2]}, {1, 1, 1});
    for (double z = 0.02; z < b.size_m[2]; z += 0.4)
      part({0, 0, z}, {s[0], s[1], 0.015}, {1, 1, 1});
  }
}

// Floor and walls as big slabs, then boxes, shelves and posters.
void add_room(const SyntheticSceneOptions& o, const SyntheticTextures& tex, SceneParts& parts) {
  using render::make_prim;
  using render::tiled;
  auto& prims = parts.prims;
  const auto& surf = tex.surfaces;
  const double half_w = o.room_half_width_m, depth = o.room_depth_m, wall_h = 4.0;
  prims.push_back(
      tiled(make_prim(Shape::kBox, {0, depth / 2, -0.05}, 0, {half_w + 1, depth / 2 + 1, 0.05},
                      make_label(SyntheticLabel::kFloor, 0)),
            surf[static_cast<size_t>(o.floor_texture) % surf.size()], {1, 1, 1}, o.texture_tile_m,
            {0.3, 0.1, 0}));
  prims.push_back(
      tiled(make_prim(Shape::kBox, {0, depth + 0.05, wall_h / 2}, 0, {half_w + 1, 0.05, wall_h / 2},
                      make_label(SyntheticLabel::kWall, 0)),
            surf[static_cast<size_t>(o.back_wall_texture) % surf.size()], {1, 1, 1},
            o.texture_tile_m, {0, 0, 0}));
  for (int side : {-1, 1}) {
    prims.push_back(tiled(make_prim(Shape::kBox, {side * (half_w + 0.05), depth / 2, wall_h / 2}, 0,
                                    {0.05, depth / 2 + 1, wall_h / 2},
                                    make_label(SyntheticLabel::kWall, side < 0 ? 1 : 2)),
                          surf[static_cast<size_t>(o.side_wall_texture) % surf.size()],
                          {0.9f, 0.95f, 1.0f}, o.texture_tile_m, {0, 0.4, 0}));
  }
  add_boxes(o, tex, 0, o.boxes.size(), parts);
  for (size_t i = 0; i < o.posters.size(); ++i) {
    const SyntheticPoster& p = o.posters[i];
    prims.push_back(poster_primitive(p, static_cast<int>(i)));
    Primitive& s = prims.back();
    s.material = render::Material::kPicture;
    const auto& set = p.group_photo ? tex.posters : tex.heads;
    s.image =
        p.picture.empty() ? &set[static_cast<size_t>(p.image_index) % set.size()] : &p.picture;
  }
}

struct Views {
  Camera left, right;
  cv::Mat left_f, right_f;          // CV_32FC3 colour
  cv::Mat left_depth, right_depth;  // CV_32FC1 Z
  cv::Mat labels;                   // CV_16UC1 of the left view
};

void draw_meshes(const SceneParts& parts, const render::Lighting& light, Views& views);

// Ray casts both views in interleaved bands of 8 rows (the top rows are cheaper than the bottom
// ones), then draws the meshes into both with the ray-cast depth as the z-buffer.
void render_views(const SyntheticSceneOptions& o, const SceneParts& parts, Views& views) {
  const cv::Size size = o.image_size;
  views.left_f.create(size, CV_32FC3);
  views.right_f.create(size, CV_32FC3);
  views.left_depth.create(size, CV_32FC1);
  views.right_depth.create(size, CV_32FC1);
  views.labels.create(size, CV_16UC1);
  const render::Lighting light = render::lighting_of(o);
  std::vector<std::thread> pool;
  const int n = o.threads;
  pool.reserve(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    pool.emplace_back([&, k] {
      for (int r0 = k * 8; r0 < size.height; r0 += 8 * n) {
        const int r1 = std::min(r0 + 8, size.height);
        render::ray_cast_rows(parts.prims, views.left, light, r0, r1, views.left_f,
                              views.left_depth, &views.labels);
        render::ray_cast_rows(parts.prims, views.right, light, r0, r1, views.right_f,
                              views.right_depth, nullptr);
      }
    });
  }
  for (auto& t : pool) t.join();
  draw_meshes(parts, light, views);
}

// Over the backdrop's cached views: only prims[first..] (the moving ones), in the pixels they can
// cover; then the meshes as render_views.
void render_views_over(const SyntheticSceneOptions& o, const SceneParts& parts, size_t first,
                       const SyntheticBackdrop& backdrop, Views& views) {
  views.left_f = backdrop.left_f.clone();
  views.right_f = backdrop.right_f.clone();
  views.left_depth = backdrop.left_depth.clone();
  views.right_depth = backdrop.right_depth.clone();
  views.labels = backdrop.labels.clone();
  const render::Lighting light = render::lighting_of(o);
  const std::vector<Primitive> moving(parts.prims.begin() + static_cast<std::ptrdiff_t>(first),
                                      parts.prims.end());
  const cv::Rect left = render::screen_bound(moving, 0, views.left, o.image_size);
  const cv::Rect right = render::screen_bound(moving, 0, views.right, o.image_size);
  std::vector<std::thread> pool;
  const int n = o.threads;
  pool.reserve(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) {
    pool.emplace_back([&, k] {
      for (int r0 = k * 8; r0 < o.image_size.height; r0 += 8 * n) {
        const cv::Rect band(0, r0, o.image_size.width, 8);
        render::ray_cast_over(moving, views.left, light, left & band, views.left_f,
                              views.left_depth, &views.labels);
        render::ray_cast_over(moving, views.right, light, right & band, views.right_f,
                              views.right_depth, nullptr);
      }
    });
  }
  for (auto& t : pool) t.join();
  draw_meshes(parts, light, views);
}

void draw_meshes(const SceneParts& parts, const render::Lighting& light, Views& views) {
  // The two views' meshes are independent: one thread each.
  std::thread right_thread([&] {
    for (const render::MeshInstance& m : parts.meshes) {
      render::raster_mesh(m, views.right, light, {&views.right_f, &views.right_depth, nullptr});
    }
  });
  for (const render::MeshInstance& m : parts.meshes) {
    render::raster_mesh(m, views.left, light, {&views.left_f, &views.left_depth, &views.labels});
  }
  right_thread.join();
}

void add_noise_in_place(cv::Mat& left_f, cv::Mat& right_f, double sigma, std::uint64_t seed) {
  cv::RNG rng(seed);
  for (cv::Mat* img : {&left_f, &right_f}) {
    if (sigma > 0) {
      cv::Mat noise(img->size(), CV_32FC3);
      rng.fill(noise, cv::RNG::NORMAL, 0.0, sigma);
      *img += noise;
    }
  }
}

void add_noise(const SyntheticSceneOptions& o, Views& views, SyntheticScene& scene) {
  if (o.keep_noise_free) {
    scene.left_noise_free = views.left_f.clone();
    scene.right_noise_free = views.right_f.clone();
  }
  add_noise_in_place(views.left_f, views.right_f, o.noise_sigma, o.seed);
  views.left_f.convertTo(scene.left, CV_8UC3);
  views.right_f.convertTo(scene.right, CV_8UC3);
}

cv::Mat disparity_of(const cv::Mat& depth, double fb) {
  cv::Mat disparity(depth.size(), CV_32FC1);
  for (int v = 0; v < depth.rows; ++v) {
    const float* z = depth.ptr<float>(v);
    float* d = disparity.ptr<float>(v);
    for (int u = 0; u < depth.cols; ++u) {
      d[u] = std::isfinite(z[u]) && z[u] > 0 ? static_cast<float>(fb / static_cast<double>(z[u]))
                                             : std::numeric_limits<float>::infinity();
    }
  }
  return disparity;
}

cv::Rect box_of_points(const std::vector<cv::Point2d>& pts, const cv::Size& size) {
  double u0 = kInf, v0 = kInf, u1 = -kInf, v1 = -kInf;
  for (const cv::Point2d& p : pts) {
    u0 = std::min(u0, p.x);
    u1 = std::max(u1, p.x);
    v0 = std::min(v0, p.y);
    v1 = std::max(v1, p.y);
  }
  if (pts.empty()) return {};
  const cv::Rect box(
      cv::Point(static_cast<int>(std::floor(u0)), static_cast<int>(std::floor(v0))),
      cv::Point(static_cast<int>(std::ceil(u1)) + 1, static_cast<int>(std::ceil(v1)) + 1));
  return box & cv::Rect(0, 0, size.width, size.height);
}

// Box and unoccluded pixel count of an ellipsoid head (sampled outline, then one ray per pixel).
void ellipsoid_truth(const Primitive& head, const Camera& cam, const cv::Mat& labels,
                     SyntheticHead& h) {
  std::vector<cv::Point2d> pts;
  for (int a = 0; a < 36; ++a) {
    for (int b = -8; b <= 8; ++b) {
      const double th = a * kPi / 18, ph = b * kPi / 16;
      const cv::Vec3d local(head.half[0] * std::cos(ph) * std::cos(th),
                            head.half[1] * std::cos(ph) * std::sin(th),
                            head.half[2] * std::sin(ph));
      const cv::Vec3d p =
          render::world_to_left(cam, head.center + render::to_world_dir(head, local));
      if (p[2] <= 0.05) continue;
      pts.emplace_back(cam.cx + cam.f * p[0] / p[2], cam.cy + cam.f * p[1] / p[2]);
    }
  }
  h.box_left = box_of_points(pts, labels.size());
  for (int v = h.box_left.y; v < h.box_left.br().y; ++v) {
    for (int u = h.box_left.x; u < h.box_left.br().x; ++u) {
      double t;
      cv::Vec3d n;
      if (render::intersect_local(head, render::to_local(head, cam.center - head.center),
                                  render::to_local(head, cam.ray(u, v)), t, n)) {
        ++h.projected_pixels;
      }
      if (labels.at<std::uint16_t>(v, u) == head.label) ++h.visible_pixels;
    }
  }
}

// Box and unoccluded pixel count of a mesh head (with its cap or hat): drawn alone into an empty
// z-buffer; the neck does not count.
void mesh_truth(const std::vector<const render::MeshInstance*>& parts, const Camera& cam,
                const cv::Mat& labels, SyntheticHead& h) {
  cv::Mat depth(labels.size(), CV_32FC1, cv::Scalar(std::numeric_limits<double>::infinity()));
  cv::Mat alone(labels.size(), CV_16UC1, cv::Scalar(0));
  const render::Lighting light{{0, 0, 1}, 1.0, 1.0};
  std::vector<cv::Point2d> pts;
  for (const render::MeshInstance* m : parts) {
    render::raster_mesh(*m, cam, light, {nullptr, &depth, &alone});
    for (const cv::Vec3f& v : m->mesh->vertices) {
      if (v[2] < m->neck_z) continue;
      const cv::Vec3d p =
          render::world_to_left(cam, m->origin + m->rot * (m->scale * cv::Vec3d(v)));
      if (p[2] > 0.05) pts.emplace_back(cam.cx + cam.f * p[0] / p[2], cam.cy + cam.f * p[1] / p[2]);
    }
  }
  h.box_left = box_of_points(pts, labels.size());
  const std::uint16_t label = parts.front()->label;
  h.projected_pixels = cv::countNonZero(alone == label);
  h.visible_pixels = cv::countNonZero(labels == label);
}

std::vector<SyntheticHead> head_truths(const SceneParts& parts, const Camera& cam,
                                       const cv::Mat& labels) {
  std::vector<SyntheticHead> heads;
  for (const render::HeadPlacement& hp : parts.heads) {
    SyntheticHead h;
    h.person = hp.person;
    h.center_left = render::world_to_left(cam, hp.center);
    if (hp.prim >= 0) {
      ellipsoid_truth(parts.prims[static_cast<size_t>(hp.prim)], cam, labels, h);
    } else {
      std::vector<const render::MeshInstance*> m;
      for (int i : hp.meshes) m.push_back(&parts.meshes[static_cast<size_t>(i)]);
      mesh_truth(m, cam, labels, h);
    }
    h.visible_fraction =
        h.projected_pixels > 0 ? static_cast<double>(h.visible_pixels) / h.projected_pixels : 0.0;
    if (h.center_left[2] > 0) {
      const double cu = cam.cx + cam.f * h.center_left[0] / h.center_left[2];
      const double cv = cam.cy + cam.f * h.center_left[1] / h.center_left[2];
      h.in_image = cu >= 0 && cu < labels.cols && cv >= 0 && cv < labels.rows;
    }
    heads.push_back(h);
  }
  return heads;
}

std::vector<SyntheticPosterTruth> poster_truths(size_t n, const cv::Mat& labels) {
  std::vector<SyntheticPosterTruth> out;
  for (size_t i = 0; i < n; ++i) {
    SyntheticPosterTruth t;
    t.poster = static_cast<int>(i);
    cv::Mat mask = labels == make_label(SyntheticLabel::kPoster, static_cast<int>(i));
    t.visible_pixels = cv::countNonZero(mask);
    if (t.visible_pixels > 0) t.box_left = cv::boundingRect(mask);
    out.push_back(t);
  }
  return out;
}

}  // namespace

const char* to_string(SyntheticPose pose) {
  switch (pose) {
    case SyntheticPose::kClassic:
      return "classic";
    case SyntheticPose::kStanding:
      return "standing";
    case SyntheticPose::kWalking:
      return "walking";
    case SyntheticPose::kSitting:
      return "sitting";
    case SyntheticPose::kCrouching:
      return "crouching";
    case SyntheticPose::kKneeling:
      return "kneeling";
    case SyntheticPose::kBending:
      return "bending";
    case SyntheticPose::kReachingUp:
      return "reaching-up";
    case SyntheticPose::kCarrying:
      return "carrying";
  }
  return "?";
}

std::ostream& operator<<(std::ostream& os, const SyntheticHead& h) {
  return os << "head{person " << h.person << ", centre " << h.center_left << ", box " << h.box_left
            << ", visible " << h.visible_fraction << "}";
}

void SyntheticSceneOptions::validate() const {
  require_option(image_size.width >= 16 && image_size.width <= 4096 && image_size.height >= 16 &&
                     image_size.height <= 4096,
                 "image_size",
                 std::to_string(image_size.width) + "x" + std::to_string(image_size.height),
                 "each side 16..4096");
  require_option(std::isfinite(focal_px) && focal_px > 0, "focal_px", str(focal_px), "> 0");
  require_option(baseline_m >= 0.01 && baseline_m <= 2, "baseline_m", str(baseline_m), "0.01..2");
  require_option(camera_height_m >= 0.3 && camera_height_m <= 10, "camera_height_m",
                 str(camera_height_m), "0.3..10");
  require_option(tilt_rad >= 0 && tilt_rad <= 1.4, "tilt_rad", str(tilt_rad), "0..1.4");
  require_option(room_depth_m >= 1 && room_depth_m <= 100, "room_depth_m", str(room_depth_m),
                 "1..100");
  require_option(room_half_width_m >= 0.5 && room_half_width_m <= 100, "room_half_width_m",
                 str(room_half_width_m), "0.5..100");
  require_option(texture_tile_m > 0, "texture_tile_m", str(texture_tile_m), "> 0");
  require_option(noise_sigma >= 0 && noise_sigma <= 50, "noise_sigma", str(noise_sigma), "0..50");
  require_option(light_ambient >= 0 && light_ambient <= 1, "light_ambient", str(light_ambient),
                 "0..1");
  require_option(cv::norm(light_dir) > 1e-9 && std::isfinite(cv::norm(light_dir)), "light_dir",
                 str(light_dir[0]) + "," + str(light_dir[1]) + "," + str(light_dir[2]),
                 "a finite non-zero vector");
  require_option(floor_texture >= 0 && back_wall_texture >= 0 && side_wall_texture >= 0,
                 "floor_texture, back_wall_texture, side_wall_texture",
                 std::to_string(floor_texture) + "," + std::to_string(back_wall_texture) + "," +
                     std::to_string(side_wall_texture),
                 ">= 0");
  require_option(brightness >= 0.05 && brightness <= 4, "brightness", str(brightness), "0.05..4");
  require_option(threads >= 1 && threads <= 64, "threads", std::to_string(threads), "1..64");
  require_option(people.size() <= 255, "people.size()", std::to_string(people.size()), "<= 255");
  for (size_t i = 0; i < people.size(); ++i) {
    const SyntheticPerson& p = people[i];
    const std::string n = "people[" + std::to_string(i) + "].";
    require_option(std::isfinite(p.floor_xy_m.x) && std::isfinite(p.floor_xy_m.y), n + "floor_xy_m",
                   str(p.floor_xy_m.x) + "," + str(p.floor_xy_m.y), "finite");
    require_option(p.height_m >= 0.9 && p.height_m <= 2.2, n + "height_m", str(p.height_m),
                   "0.9..2.2");
    require_option(std::abs(p.yaw_rad) <= kPi, n + "yaw_rad", str(p.yaw_rad), "-pi..pi");
    require_option(p.head_width_m >= 0.12 && p.head_width_m <= 0.25, n + "head_width_m",
                   str(p.head_width_m), "0.12..0.25");
    require_option(p.head_height_m >= 0.16 && p.head_height_m <= 0.30, n + "head_height_m",
                   str(p.head_height_m), "0.16..0.30");
    require_option(p.head_depth_m >= 0.12 && p.head_depth_m <= 0.28, n + "head_depth_m",
                   str(p.head_depth_m), "0.12..0.28");
    require_option(p.face_index >= 0, n + "face_index", std::to_string(p.face_index), ">= 0");
    require_option(p.clothes_index >= 0, n + "clothes_index", std::to_string(p.clothes_index),
                   ">= 0");
    require_option(p.head_mesh >= -1 && p.head_mesh < static_cast<int>(head_meshes.size()),
                   n + "head_mesh", std::to_string(p.head_mesh),
                   "-1 or an index into head_meshes (" + std::to_string(head_meshes.size()) + ")");
    require_option(std::abs(p.head_pitch_rad) <= 0.8, n + "head_pitch_rad", str(p.head_pitch_rad),
                   "-0.8..0.8");
    require_option(p.carried_box_lift_m >= 0 && p.carried_box_lift_m <= 0.6,
                   n + "carried_box_lift_m", str(p.carried_box_lift_m), "0..0.6");
    require_option(std::abs(p.head_yaw_rad) <= 1.6, n + "head_yaw_rad", str(p.head_yaw_rad),
                   "-1.6..1.6");
    require_option(std::abs(p.head_roll_rad) <= 0.8, n + "head_roll_rad", str(p.head_roll_rad),
                   "-0.8..0.8");
  }
  for (size_t i = 0; i < head_meshes.size(); ++i) {
    require_option(head_meshes[i] && !head_meshes[i]->triangles.empty(),
                   "head_meshes[" + std::to_string(i) + "]", "empty", "a loaded mesh");
  }
  for (size_t i = 0; i < posters.size(); ++i) {
    const SyntheticPoster& p = posters[i];
    const std::string n = "posters[" + std::to_string(i) + "].";
    require_option(p.bottom_m >= 0, n + "bottom_m", str(p.bottom_m), ">= 0");
    require_option(p.width_m >= 0.05 && p.width_m <= 5, n + "width_m", str(p.width_m), "0.05..5");
    require_option(p.height_m >= 0.05 && p.height_m <= 5, n + "height_m", str(p.height_m),
                   "0.05..5");
    require_option(p.image_index >= 0, n + "image_index", std::to_string(p.image_index), ">= 0");
    require_option(p.thickness_m >= 0.001 && p.thickness_m <= 0.2, n + "thickness_m",
                   str(p.thickness_m), "0.001..0.2");
    require_option(p.picture.empty() || p.picture.type() == CV_8UC3, n + "picture",
                   "type " + std::to_string(p.picture.type()), "an 8-bit BGR image");
  }
  for (size_t i = 0; i < boxes.size(); ++i) {
    const SyntheticBox& b = boxes[i];
    const std::string n = "boxes[" + std::to_string(i) + "].";
    for (int k = 0; k < 3; ++k) {
      require_option(b.size_m[k] >= 0.01 && b.size_m[k] <= 20, n + "size_m", str(b.size_m[k]),
                     "each 0.01..20");
    }
    require_option(b.texture_index >= 0, n + "texture_index", std::to_string(b.texture_index),
                   ">= 0");
    require_option(b.bottom_m >= 0 && b.bottom_m <= 10 && (!b.shelf || b.bottom_m == 0),
                   n + "bottom_m", str(b.bottom_m), "0..10 (0 for a shelf)");
  }
}

void RandomSceneOptions::validate() const {
  require_option(min_people >= 0 && max_people <= 8 && min_people <= max_people, "min_people",
                 std::to_string(min_people) + ".." + std::to_string(max_people),
                 "0 <= min_people <= max_people <= 8");
  require_option(min_head_depth_m > 0 && min_head_depth_m < max_head_depth_m, "min_head_depth_m",
                 str(min_head_depth_m) + ".." + str(max_head_depth_m), "0 < min < max");
  require_option(max_yaw_rad >= 0 && max_yaw_rad <= kPi, "max_yaw_rad", str(max_yaw_rad), "0..pi");
  require_option(sitting_probability >= 0 && sitting_probability <= 1, "sitting_probability",
                 str(sitting_probability), "0..1");
  require_option(min_posters >= 0 && max_posters <= 8 && min_posters <= max_posters, "min_posters",
                 std::to_string(min_posters) + ".." + std::to_string(max_posters),
                 "0 <= min <= max <= 8");
  require_option(min_boxes >= 0 && max_boxes <= 8 && min_boxes <= max_boxes, "min_boxes",
                 std::to_string(min_boxes) + ".." + std::to_string(max_boxes),
                 "0 <= min <= max <= 8");
  base.validate();
}

SyntheticTextures load_synthetic_textures(const std::filesystem::path& dir) {
  SyntheticTextures t;
  t.heads = load_folder(dir / "heads");
  t.posters = load_folder(dir / "posters");
  t.surfaces = load_folder(dir / "textures");
  return t;
}

namespace {

void require_textures(const SyntheticTextures& tex) {
  if (tex.heads.empty() || tex.posters.empty() || tex.surfaces.empty()) {
    throw Error("render_scene: the textures are not loaded (load_synthetic_textures)");
  }
}

Views make_views(const SyntheticSceneOptions& o) {
  Views views;
  views.left = render::make_camera(o, 0.0);
  views.right = render::make_camera(o, o.baseline_m);
  return views;
}

SyntheticScene finish_scene(const SyntheticSceneOptions& o, const SceneParts& parts, Views& views) {
  SyntheticScene scene;
  const Camera& cam = views.left;
  scene.rig = make_rectified_rig(o.image_size, o.focal_px, {cam.cx, cam.cy}, o.baseline_m);
  // Floor z = 0 in the world: n_left = (right.z, down.z, forward.z), n.x + h = 0.
  const cv::Vec3d n_left(cam.right[2], cam.down[2], cam.forward[2]);
  scene.rig.floor_plane = cv::Vec4d(n_left[0], n_left[1], n_left[2], o.camera_height_m);
  scene.rig.camera_height = o.camera_height_m;
  add_noise(o, views, scene);
  scene.depth = views.left_depth;
  scene.labels = views.labels;
  scene.disparity = disparity_of(scene.depth, o.focal_px * o.baseline_m);
  scene.heads = head_truths(parts, cam, scene.labels);
  scene.posters = poster_truths(o.posters.size(), scene.labels);
  for (size_t i = 0; i < o.posters.size(); ++i) {
    const Primitive board = poster_primitive(o.posters[i], static_cast<int>(i));
    const cv::Vec3d face = board.center + render::to_world_dir(board, {0, board.half[1], 0});
    scene.posters[i].center_left = render::world_to_left(cam, face);
  }
  return scene;
}

// Everything but the people and the boxes a sequence moves is the same.
bool same_static(const SyntheticSceneOptions& a, const SyntheticSceneOptions& b) {
  const auto same_box = [](const SyntheticBox& x, const SyntheticBox& y) {
    return x.floor_xy_m == y.floor_xy_m && x.size_m == y.size_m && x.yaw_rad == y.yaw_rad &&
           x.texture_index == y.texture_index && x.shelf == y.shelf && x.bottom_m == y.bottom_m;
  };
  const auto same_poster = [](const SyntheticPoster& x, const SyntheticPoster& y) {
    return x.floor_xy_m == y.floor_xy_m && x.bottom_m == y.bottom_m && x.width_m == y.width_m &&
           x.height_m == y.height_m && x.yaw_rad == y.yaw_rad && x.group_photo == y.group_photo &&
           x.image_index == y.image_index && x.flat == y.flat && x.thickness_m == y.thickness_m &&
           x.picture.data == y.picture.data;
  };
  if (!(a.image_size == b.image_size && a.focal_px == b.focal_px && a.baseline_m == b.baseline_m &&
        a.camera_height_m == b.camera_height_m && a.tilt_rad == b.tilt_rad &&
        a.room_depth_m == b.room_depth_m && a.room_half_width_m == b.room_half_width_m &&
        a.texture_tile_m == b.texture_tile_m && a.floor_texture == b.floor_texture &&
        a.back_wall_texture == b.back_wall_texture && a.side_wall_texture == b.side_wall_texture &&
        a.light_ambient == b.light_ambient && a.light_dir == b.light_dir &&
        a.brightness == b.brightness && a.posters.size() == b.posters.size() &&
        a.boxes.size() >= b.boxes.size()))
    return false;
  for (size_t i = 0; i < b.boxes.size(); ++i)
    if (!same_box(a.boxes[i], b.boxes[i])) return false;
  for (size_t i = 0; i < b.posters.size(); ++i)
    if (!same_poster(a.posters[i], b.posters[i])) return false;
  return true;
}

}  // namespace

void add_sensor_noise(const cv::Mat& left_f, const cv::Mat& right_f, double sigma,
                      std::uint64_t seed, cv::Mat& left, cv::Mat& right) {
  require_option(
      left_f.type() == CV_32FC3 && right_f.type() == CV_32FC3 && left_f.size() == right_f.size(),
      "add_sensor_noise views", "", "two CV_32FC3 views of one size");
  cv::Mat l = left_f.clone(), r = right_f.clone();
  add_noise_in_place(l, r, sigma, seed);
  l.convertTo(left, CV_8UC3);
  r.convertTo(right, CV_8UC3);
}

SyntheticScene render_scene(const SyntheticSceneOptions& o, const SyntheticTextures& tex) {
  o.validate();
  require_textures(tex);
  Stopwatch watch;
  Views views = make_views(o);
  SceneParts parts;
  add_room(o, tex, parts);
  for (size_t i = 0; i < o.people.size(); ++i) {
    render::add_person(o.people[i], static_cast<int>(i), o, tex, parts);
  }
  render_views(o, parts, views);
  SyntheticScene scene = finish_scene(o, parts, views);
  scene.render_ms = watch.elapsed_ms();
  return scene;
}

double right_camera_share(const SyntheticScene& scene, int head, int radius_px) {
  const SyntheticHead& h = scene.heads.at(static_cast<size_t>(head));
  const std::uint16_t label = make_label(SyntheticLabel::kHead, head);
  int all = 0, seen = 0;
  for (int v = h.box_left.y; v < h.box_left.br().y; ++v) {
    for (int u = h.box_left.x; u < h.box_left.br().x; ++u) {
      if (scene.labels.at<std::uint16_t>(v, u) != label) continue;
      ++all;
      seen += scene.disparity.at<float>(v, u) <= static_cast<float>(u - radius_px) ? 1 : 0;
    }
  }
  return all > 0 ? static_cast<double>(seen) / all : 0.0;
}

double person_floor_distance(const SyntheticPerson& person, cv::Point2d floor_xy_m,
                             const SyntheticSceneOptions& o, const SyntheticTextures& tex) {
  require_textures(tex);
  SceneParts parts;
  render::add_person(person, 0, o, tex, parts);
  double best = kInf;
  const auto consider = [&](const cv::Vec3d& w) {
    best = std::min(best, std::hypot(w[0] - floor_xy_m.x, w[1] - floor_xy_m.y));
  };
  constexpr int kAz = 60, kSteps = 8;  // 6 degrees; 8 steps along each side or axis
  for (const Primitive& s : parts.prims) {
    const auto local = [&](double x, double y, double z) {
      consider(s.center + s.rot * cv::Vec3d(x * s.half[0], y * s.half[1], z * s.half[2]));
    };
    for (int a = 0; a < kAz; ++a) {
      const double th = 2 * kPi * a / kAz, c = std::cos(th), sn = std::sin(th);
      for (int k = 0; k <= kSteps; ++k) {
        const double z = -1.0 + 2.0 * k / kSteps;
        switch (s.shape) {
          case Shape::kEllipsoid: {
            const double ph = kPi * (z / 2);  // -pi/2..pi/2
            local(std::cos(ph) * c, std::cos(ph) * sn, std::sin(ph));
            break;
          }
          case Shape::kCylinder:
            local(c, sn, z);
            break;
          case Shape::kBox: {  // the side walls' outline at this height (a square "circle")
            const double m = std::max(std::abs(c), std::abs(sn));
            local(c / m, sn / m, z);
            break;
          }
        }
      }
    }
  }
  for (const render::MeshInstance& m : parts.meshes) {
    for (const cv::Vec3f& v : m.mesh->vertices)
      consider(m.origin + m.rot * (m.scale * cv::Vec3d(v)));
  }
  return best;
}

SyntheticBackdrop render_backdrop(const SyntheticSceneOptions& options,
                                  const SyntheticTextures& tex) {
  SyntheticSceneOptions o = options;
  o.people.clear();
  o.validate();
  require_textures(tex);
  Views views = make_views(o);
  SceneParts parts;
  add_room(o, tex, parts);
  render_views(o, parts, views);
  return {o, views.left_f, views.right_f, views.left_depth, views.right_depth, views.labels};
}

SyntheticScene render_scene(const SyntheticSceneOptions& o, const SyntheticTextures& tex,
                            const SyntheticBackdrop& backdrop) {
  o.validate();
  require_textures(tex);
  if (!same_static(o, backdrop.options))
    throw Error(
        "render_scene: the options do not extend the backdrop's (camera, room, lighting, "
        "posters and the first boxes must be the same)");
  Stopwatch watch;
  Views views = make_views(o);
  SceneParts parts;
  add_room(backdrop.options, tex, parts);
  const size_t first_moving = parts.prims.size();
  add_boxes(o, tex, backdrop.options.boxes.size(), o.boxes.size(), parts);
  for (size_t i = 0; i < o.people.size(); ++i) {
    render::add_person(o.people[i], static_cast<int>(i), o, tex, parts);
  }
  render_views_over(o, parts, first_moving, backdrop, views);
  SyntheticScene scene = finish_scene(o, parts, views);
  scene.render_ms = watch.elapsed_ms();
  return scene;
}

struct SyntheticStaticGeometry::Impl {
  SceneParts parts;
  Camera left;
  double baseline_m = 0;
};

SyntheticStaticGeometry::SyntheticStaticGeometry(const SyntheticSceneOptions& options,
                                                 const SyntheticTextures& tex)
    : impl_(std::make_unique<Impl>()) {
  SyntheticSceneOptions o = options;
  o.people.clear();
  o.validate();
  require_textures(tex);
  add_room(o, tex, impl_->parts);
  impl_->left = render::make_camera(o, 0.0);
  impl_->baseline_m = o.baseline_m;
}
SyntheticStaticGeometry::~SyntheticStaticGeometry() = default;
SyntheticStaticGeometry::SyntheticStaticGeometry(SyntheticStaticGeometry&&) noexcept = default;
SyntheticStaticGeometry& SyntheticStaticGeometry::operator=(SyntheticStaticGeometry&&) noexcept =
    default;

bool SyntheticStaticGeometry::segment_clear(const cv::Vec3d& a_left, const cv::Vec3d& b_left,
                                            double eps_m) const {
  const cv::Vec3d a = render::left_to_world(impl_->left, a_left);
  const cv::Vec3d b = render::left_to_world(impl_->left, b_left);
  const double length = cv::norm(b - a);
  if (length <= eps_m) return true;
  const double t_max = length - eps_m;
  return render::first_hit(impl_->parts.prims, a, (b - a) / length, t_max) >= t_max;
}

bool SyntheticStaticGeometry::visible_from_left(const cv::Vec3d& p_left) const {
  return segment_clear({0, 0, 0}, p_left);
}

bool SyntheticStaticGeometry::visible_from_right(const cv::Vec3d& p_left) const {
  return segment_clear({impl_->baseline_m, 0, 0}, p_left);
}

namespace {

// The random draws and placement tests random_scene_options shares between its steps (the order
// of the draws is the seed's contract: keep it).
struct Placer {
  const SyntheticSceneOptions& o;
  Camera cam;
  std::mt19937_64 rng;
  std::vector<cv::Point2d> taken;

  double uni(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
  int pick(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); }
  bool free_at(cv::Point2d xy, double gap) const {
    if (std::abs(xy.x) > o.room_half_width_m - 0.4 || xy.y > o.room_depth_m - 0.6 || xy.y < 0.3) {
      return false;
    }
    return std::all_of(taken.begin(), taken.end(),
                       [&](cv::Point2d q) { return cv::norm(q - xy) >= gap; });
  }
  // A point at depth z in the left frame, at image column u, whose world height is z_world.
  std::pair<cv::Vec3d, cv::Vec3d> place(double depth, double u, double z_world) const {
    const double y =
        (o.camera_height_m - z_world - depth * std::sin(o.tilt_rad)) / std::cos(o.tilt_rad);
    const cv::Vec3d p_left((u - cam.cx) * depth / cam.f, y, depth);
    return {p_left, render::left_to_world(cam, p_left)};
  }
  bool in_view(const cv::Vec3d& p_left, double half_w, double half_h) const {
    const double pu = cam.cx + cam.f * p_left[0] / p_left[2];
    const double pv = cam.cy + cam.f * p_left[1] / p_left[2];
    const double ru = cam.f * half_w / p_left[2], rv = cam.f * half_h / p_left[2];
    return pu - ru >= 2 && pu + ru < o.image_size.width - 2 && pv - rv >= 2 &&
           pv + rv < o.image_size.height - 2;
  }
};

void place_people(const RandomSceneOptions& ro, const SyntheticTextures& tex, Placer& pl,
                  SyntheticSceneOptions& o) {
  const double w = o.image_size.width;
  const int n_people = pl.pick(ro.min_people, ro.max_people);
  for (int k = 0; k < n_people; ++k) {
    for (int attempt = 0; attempt < 300; ++attempt) {
      SyntheticPerson p;
      p.sitting = pl.uni(0, 1) < ro.sitting_probability;
      p.height_m = p.sitting ? pl.uni(1.20, 1.38) : pl.uni(1.58, 1.92);
      p.head_width_m = pl.uni(0.16, 0.20);
      p.head_height_m = pl.uni(0.22, 0.25);
      p.head_depth_m = pl.uni(0.19, 0.23);
      p.yaw_rad = pl.uni(-ro.max_yaw_rad, ro.max_yaw_rad);
      const double depth = pl.uni(ro.min_head_depth_m, ro.max_head_depth_m);
      const auto [p_left, p_world] =
          pl.place(depth, pl.uni(0.08 * w, 0.92 * w), p.height_m - p.head_height_m / 2);
      if (!pl.in_view(p_left, 0.13, 0.16)) continue;
      const cv::Point2d xy(p_world[0], p_world[1]);
      if (!pl.free_at(xy, 0.65)) continue;
      p.floor_xy_m = xy;
      p.face_index = pl.pick(0, static_cast<int>(tex.heads.size()) - 1);
      p.clothes_index = pl.pick(0, static_cast<int>(tex.surfaces.size()) - 1);
      // The original drew these as constructor arguments, which GCC evaluates right to left.
      const int r = pl.pick(60, 255), g = pl.pick(60, 255), b = pl.pick(60, 255);
      p.clothes_tint =
          cv::Vec3b(static_cast<uchar>(b), static_cast<uchar>(g), static_cast<uchar>(r));
      const int hair = pl.pick(10, 90);
      p.hair_bgr = cv::Vec3b(static_cast<uchar>(hair * 0.7), static_cast<uchar>(hair * 0.85),
                             static_cast<uchar>(hair));
      pl.taken.push_back(xy);
      o.people.push_back(p);
      break;
    }
  }
}

void place_posters(const RandomSceneOptions& ro, Placer& pl, SyntheticSceneOptions& o) {
  const double w = o.image_size.width;
  const int n_posters = pl.pick(ro.min_posters, ro.max_posters);
  for (int k = 0; k < n_posters; ++k) {
    for (int attempt = 0; attempt < 300; ++attempt) {
      SyntheticPoster p;
      p.group_photo = pl.uni(0, 1) < 0.25;
      p.width_m = p.group_photo ? pl.uni(0.8, 1.4) : pl.uni(0.2, 0.45);
      p.height_m = p.width_m * (p.group_photo ? 0.75 : 1.3);
      p.bottom_m = pl.uni(0.9, 1.6);
      p.yaw_rad = pl.uni(-0.5, 0.5);
      p.image_index = pl.pick(0, 1000);
      const double depth = pl.uni(std::max(1.2, ro.min_head_depth_m), ro.max_head_depth_m + 1.0);
      const auto [p_left, p_world] =
          pl.place(depth, pl.uni(0.1 * w, 0.9 * w), p.bottom_m + p.height_m / 2);
      if (!pl.in_view(p_left, p.width_m / 2, p.height_m / 2)) continue;
      const cv::Point2d xy(p_world[0], p_world[1]);
      if (!pl.free_at(xy, 0.8)) continue;
      p.floor_xy_m = xy;
      pl.taken.push_back(xy);
      o.posters.push_back(p);
      break;
    }
  }
}

void place_boxes(const RandomSceneOptions& ro, Placer& pl, SyntheticSceneOptions& o) {
  const int n_boxes = pl.pick(ro.min_boxes, ro.max_boxes);
  for (int k = 0; k < n_boxes; ++k) {
    for (int attempt = 0; attempt < 100; ++attempt) {
      SyntheticBox b;
      const double sx = pl.uni(0.4, 1.2), sy = pl.uni(0.4, 1.0), sz = pl.uni(0.5, 1.3);
      b.size_m = {sx, sy, sz};
      const double x = pl.uni(-o.room_half_width_m + 0.8, o.room_half_width_m - 0.8);
      const double y = pl.uni(2.0, o.room_depth_m - 0.8);
      b.floor_xy_m = {x, y};
      b.yaw_rad = pl.uni(-0.6, 0.6);
      b.texture_index = pl.pick(0, 100);
      if (!pl.free_at(b.floor_xy_m, 1.2)) continue;
      pl.taken.push_back(b.floor_xy_m);
      o.boxes.push_back(b);
      break;
    }
  }
}

}  // namespace

SyntheticSceneOptions random_scene_options(const RandomSceneOptions& ro, std::uint64_t seed,
                                           const SyntheticTextures& tex) {
  ro.validate();
  SyntheticSceneOptions o = ro.base;
  o.people.clear();
  o.posters.clear();
  o.boxes.clear();
  o.seed = seed;
  Placer pl{o, render::make_camera(o, 0.0), std::mt19937_64(seed), {}};
  place_people(ro, tex, pl, o);
  place_posters(ro, pl, o);
  place_boxes(ro, pl, o);
  return o;
}

}  // namespace headloc
