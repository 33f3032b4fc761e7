#include "headloc/testing/synthetic_scene.h"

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

namespace headloc {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

std::string str(double v) { return std::to_string(v); }

enum class Shape { kBox, kEllipsoid, kCylinder };
enum class Material { kTiled, kFace, kPicture, kSolid };

// One surface of the scene, in a local frame: p_local = Rz(-yaw) (p_world - center).
struct Primitive {
  Shape shape = Shape::kBox;
  cv::Vec3d center;
  double cos_yaw = 1.0, sin_yaw = 0.0;
  cv::Vec3d half;  // box half extents; ellipsoid radii; cylinder (rx, ry, half height)
  double bound_radius = 0.0;
  std::uint16_t label = 0;
  Material material = Material::kSolid;
  const cv::Mat* image = nullptr;  // texture, face or picture photo
  cv::Vec3f tint{1.f, 1.f, 1.f};   // multiplier for kTiled; colour (BGR 0..255) for kSolid and hair
  double tile_m = 1.0;
  cv::Vec3d tex_offset;  // tiling offset, metres
};

struct Hit {
  double t = kInf;
  int primitive = -1;
  cv::Vec3d p_local, n_local;
};

cv::Vec3d to_local(const Primitive& s, const cv::Vec3d& v) {
  return {s.cos_yaw * v[0] + s.sin_yaw * v[1], -s.sin_yaw * v[0] + s.cos_yaw * v[1], v[2]};
}
cv::Vec3d to_world_dir(const Primitive& s, const cv::Vec3d& v) {
  return {s.cos_yaw * v[0] - s.sin_yaw * v[1], s.sin_yaw * v[0] + s.cos_yaw * v[1], v[2]};
}

// Ray (o, d) in the local frame against the primitive; returns t > eps of the first hit.
bool intersect_local(const Primitive& s, const cv::Vec3d& o, const cv::Vec3d& d, double& t_out,
                     cv::Vec3d& n_out) {
  constexpr double kEps = 1e-6;
  const cv::Vec3d& h = s.half;
  if (s.shape == Shape::kBox) {
    double t0 = -kInf, t1 = kInf;
    int axis0 = -1;
    double sign0 = 0;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(d[a]) < 1e-12) {
        if (o[a] < -h[a] || o[a] > h[a]) return false;
        continue;
      }
      double ta = (-h[a] - o[a]) / d[a], tb = (h[a] - o[a]) / d[a];
      double sa = -1;
      if (ta > tb) {
        std::swap(ta, tb);
        sa = 1;
      }
      if (ta > t0) {
        t0 = ta;
        axis0 = a;
        sign0 = sa;
      }
      t1 = std::min(t1, tb);
      if (t0 > t1) return false;
    }
    if (t0 <= kEps || axis0 < 0) return false;  // camera inside a box: ignore it
    t_out = t0;
    n_out = {0, 0, 0};
    n_out[axis0] = sign0;
    return true;
  }
  if (s.shape == Shape::kEllipsoid) {
    const cv::Vec3d os(o[0] / h[0], o[1] / h[1], o[2] / h[2]);
    const cv::Vec3d ds(d[0] / h[0], d[1] / h[1], d[2] / h[2]);
    const double a = ds.dot(ds), b = os.dot(ds), c = os.dot(os) - 1.0;
    const double disc = b * b - a * c;
    if (disc < 0) return false;
    const double t = (-b - std::sqrt(disc)) / a;
    if (t <= kEps) return false;
    const cv::Vec3d p = o + t * d;
    t_out = t;
    n_out =
        cv::normalize(cv::Vec3d(p[0] / (h[0] * h[0]), p[1] / (h[1] * h[1]), p[2] / (h[2] * h[2])));
    return true;
  }
  // Vertical elliptic cylinder with caps.
  double best = kInf;
  cv::Vec3d best_n;
  {
    const double ox = o[0] / h[0], oy = o[1] / h[1], dx = d[0] / h[0], dy = d[1] / h[1];
    const double a = dx * dx + dy * dy, b = ox * dx + oy * dy, c = ox * ox + oy * oy - 1.0;
    const double disc = b * b - a * c;
    if (a > 1e-12 && disc >= 0) {
      const double t = (-b - std::sqrt(disc)) / a;
      const double z = o[2] + t * d[2];
      if (t > kEps && std::abs(z) <= h[2]) {
        best = t;
        const cv::Vec3d p = o + t * d;
        best_n = cv::normalize(cv::Vec3d(p[0] / (h[0] * h[0]), p[1] / (h[1] * h[1]), 0));
      }
    }
  }
  if (std::abs(d[2]) > 1e-12) {
    for (double zc : {h[2], -h[2]}) {
      const double t = (zc - o[2]) / d[2];
      if (t <= kEps || t >= best) continue;
      const double x = (o[0] + t * d[0]) / h[0], y = (o[1] + t * d[1]) / h[1];
      if (x * x + y * y <= 1.0) {
        best = t;
        best_n = {0, 0, zc > 0 ? 1.0 : -1.0};
      }
    }
  }
  if (best == kInf) return false;
  t_out = best;
  n_out = best_n;
  return true;
}

// Bilinear lookup with wrap-around (tiling) or clamping.
cv::Vec3f sample(const cv::Mat& image, double u, double v, bool wrap) {
  const int w = image.cols, h = image.rows;
  double x = u * w - 0.5, y = v * h - 0.5;
  if (wrap) {
    x = std::fmod(x, w);
    if (x < 0) x += w;
    y = std::fmod(y, h);
    if (y < 0) y += h;
  } else {
    x = std::clamp(x, 0.0, w - 1.0);
    y = std::clamp(y, 0.0, h - 1.0);
  }
  const int x0 = std::min(static_cast<int>(x), w - 1), y0 = std::min(static_cast<int>(y), h - 1);
  const int x1 = wrap ? (x0 + 1) % w : std::min(x0 + 1, w - 1);
  const int y1 = wrap ? (y0 + 1) % h : std::min(y0 + 1, h - 1);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const auto px = [&](int xx, int yy) {
    const cv::Vec3b& c = image.at<cv::Vec3b>(yy, xx);
    return cv::Vec3f(c[0], c[1], c[2]);
  };
  return (1 - fy) * ((1 - fx) * px(x0, y0) + fx * px(x1, y0)) +
         fy * ((1 - fx) * px(x0, y1) + fx * px(x1, y1));
}

cv::Vec3f surface_colour(const Primitive& s, const cv::Vec3d& p, const cv::Vec3d& n) {
  switch (s.material) {
    case Material::kSolid:
      return s.tint;
    case Material::kTiled: {
      // Tile over the two local axes the face spans.
      const cv::Vec3d q = p + s.tex_offset;
      double a, b;
      if (std::abs(n[2]) > 0.7) {
        a = q[0];
        b = q[1];
      } else if (std::abs(n[0]) > std::abs(n[1])) {
        a = q[1];
        b = -q[2];
      } else {
        a = q[0];
        b = -q[2];
      }
      const cv::Vec3f c = sample(*s.image, a / s.tile_m, b / s.tile_m, true);
      return {c[0] * s.tint[0], c[1] * s.tint[1], c[2] * s.tint[2]};
    }
    case Material::kFace: {
      // Orthographic projection of the photo onto the front (+y) half; hair behind.
      const cv::Vec3d u(p[0] / s.half[0], p[1] / s.half[1], p[2] / s.half[2]);
      const cv::Vec3f photo = sample(*s.image, 0.5 - 0.5 * u[0], 0.5 - 0.5 * u[2], false);
      const double w = std::clamp((u[1] + 0.15) / 0.4, 0.0, 1.0);
      const float wf = static_cast<float>(w * w * (3 - 2 * w));
      return wf * photo + (1 - wf) * s.tint;
    }
    case Material::kPicture: {
      if (n[1] > 0.5) {
        return sample(*s.image, 0.5 - 0.5 * p[0] / s.half[0], 0.5 - 0.5 * p[2] / s.half[2], false);
      }
      return {200, 200, 200};
    }
  }
  return {0, 0, 0};
}

struct Camera {
  cv::Vec3d center;                // world
  cv::Vec3d right, down, forward;  // world directions of the camera axes
  double f, cx, cy;
};

class Renderer {
 public:
  Renderer(const std::vector<Primitive>& prims) : prims_(prims) {}

  Hit trace(const cv::Vec3d& o, const cv::Vec3d& d) const {
    Hit hit;
    for (size_t i = 0; i < prims_.size(); ++i) {
      const Primitive& s = prims_[i];
      const cv::Vec3d oc = s.center - o;
      const double along = oc.dot(d);
      if (oc.dot(oc) - along * along > s.bound_radius * s.bound_radius) continue;
      if (along + s.bound_radius < 0 || along - s.bound_radius > hit.t) continue;
      const cv::Vec3d ol = to_local(s, o - s.center), dl = to_local(s, d);
      double t;
      cv::Vec3d n;
      if (intersect_local(s, ol, dl, t, n) && t < hit.t) {
        hit.t = t;
        hit.primitive = static_cast<int>(i);
        hit.p_local = ol + t * dl;
        hit.n_local = n;
      }
    }
    return hit;
  }

  // Renders rows [row0, row1) of one view.
  void render_rows(const Camera& cam, int row0, int row1, double ambient, cv::Mat& colour,
                   cv::Mat* depth, cv::Mat* labels) const {
    const cv::Vec3d light = cv::normalize(cv::Vec3d(0.3, -0.6, 1.0));
    for (int v = row0; v < row1; ++v) {
      auto* out = colour.ptr<cv::Vec3f>(v);
      for (int u = 0; u < colour.cols; ++u) {
        const cv::Vec3d d = cv::normalize(cam.forward + ((u - cam.cx) / cam.f) * cam.right +
                                          ((v - cam.cy) / cam.f) * cam.down);
        const Hit hit = trace(cam.center, d);
        if (hit.primitive < 0) {
          out[u] = {0, 0, 0};
          if (depth) depth->at<float>(v, u) = std::numeric_limits<float>::infinity();
          if (labels) labels->at<std::uint16_t>(v, u) = 0;
          continue;
        }
        const Primitive& s = prims_[static_cast<size_t>(hit.primitive)];
        const cv::Vec3f c = surface_colour(s, hit.p_local, hit.n_local);
        const cv::Vec3d n_world = to_world_dir(s, hit.n_local);
        const double shade = ambient + (1 - ambient) * std::max(0.0, n_world.dot(light));
        out[u] = c * static_cast<float>(shade);
        if (depth) depth->at<float>(v, u) = static_cast<float>(hit.t * d.dot(cam.forward));
        if (labels) labels->at<std::uint16_t>(v, u) = s.label;
      }
    }
  }

 private:
  const std::vector<Primitive>& prims_;
};

Primitive make_prim(Shape shape, cv::Vec3d center, double yaw, cv::Vec3d half,
                    std::uint16_t label) {
  Primitive s;
  s.shape = shape;
  s.center = center;
  s.cos_yaw = std::cos(yaw);
  s.sin_yaw = std::sin(yaw);
  s.half = half;
  s.bound_radius = cv::norm(half) * 1.0001;
  s.label = label;
  return s;
}

Primitive tiled(Primitive s, const cv::Mat& image, cv::Vec3f tint, double tile, cv::Vec3d offset) {
  s.material = Material::kTiled;
  s.image = &image;
  s.tint = tint;
  s.tile_m = tile;
  s.tex_offset = offset;
  return s;
}

Primitive solid(Primitive s, cv::Vec3f colour) {
  s.material = Material::kSolid;
  s.tint = colour;
  return s;
}

cv::Vec3f skin_colour_of(const cv::Mat& face) {
  const cv::Rect centre(face.cols * 3 / 10, face.rows * 4 / 10, face.cols * 4 / 10,
                        face.rows * 3 / 10);
  const cv::Scalar m = cv::mean(face(centre));
  return {static_cast<float>(m[0]), static_cast<float>(m[1]), static_cast<float>(m[2])};
}

// World yaw that turns local +y towards the camera's foot, plus the person's own yaw.
double facing_alpha(cv::Point2d xy, double yaw) {
  const double phi = std::atan2(-xy.y, -xy.x) + yaw;
  return phi - kPi / 2;
}

void add_person(const SyntheticPerson& p, int index, const SyntheticTextures& tex,
                std::vector<Primitive>& prims) {
  const double a = facing_alpha(p.floor_xy_m, p.yaw_rad);
  const double ca = std::cos(a), sa = std::sin(a);
  const auto at = [&](double lx, double ly, double z) {
    return cv::Vec3d(p.floor_xy_m.x + ca * lx - sa * ly, p.floor_xy_m.y + sa * lx + ca * ly, z);
  };
  const cv::Mat& face = tex.heads[static_cast<size_t>(p.face_index) % tex.heads.size()];
  const cv::Mat& cloth = tex.surfaces[static_cast<size_t>(p.clothes_index) % tex.surfaces.size()];
  const cv::Vec3f tint(p.clothes_tint[0] / 255.f, p.clothes_tint[1] / 255.f,
                       p.clothes_tint[2] / 255.f);
  const cv::Vec3f skin = skin_colour_of(face);
  const int i = index;
  const double hh = p.head_height_m;
  const double z_head = p.height_m - hh / 2;
  const double z_shoulder = p.height_m - hh - 0.07;

  Primitive head = make_prim(Shape::kEllipsoid, at(0, 0, z_head), a,
                             {p.head_width_m / 2, p.head_depth_m / 2, hh / 2},
                             make_label(SyntheticLabel::kHead, i));
  head.material = Material::kFace;
  head.image = &face;
  head.tint = cv::Vec3f(p.hair_bgr[0], p.hair_bgr[1], p.hair_bgr[2]);
  prims.push_back(head);

  const double neck_bottom = z_shoulder - 0.03, neck_top = z_head - 0.02;
  prims.push_back(solid(
      make_prim(Shape::kCylinder, at(0, -0.015, (neck_bottom + neck_top) / 2), a,
                {0.055, 0.055, (neck_top - neck_bottom) / 2}, make_label(SyntheticLabel::kNeck, i)),
      skin));

  const double hip = p.sitting ? 0.50 : 0.48 * p.height_m;
  const cv::Vec3d offset(0.37 * i, 0.11 * i, 0.0);
  prims.push_back(
      tiled(make_prim(Shape::kCylinder, at(0, 0, (hip + z_shoulder) / 2), a,
                      {0.19, 0.115, (z_shoulder - hip) / 2}, make_label(SyntheticLabel::kBody, i)),
            cloth, tint, 0.5, offset));
  const cv::Vec3f leg_tint = tint * 0.55f;
  if (!p.sitting) {
    for (double lx : {-0.09, 0.09}) {
      prims.push_back(tiled(make_prim(Shape::kCylinder, at(lx, 0, hip / 2), a,
                                      {0.075, 0.08, hip / 2}, make_label(SyntheticLabel::kBody, i)),
                            cloth, leg_tint, 0.5, offset));
    }
  } else {
    prims.push_back(tiled(make_prim(Shape::kBox, at(0, 0.2, 0.47), a, {0.17, 0.24, 0.07},
                                    make_label(SyntheticLabel::kBody, i)),
                          cloth, leg_tint, 0.5, offset));
    for (double lx : {-0.09, 0.09}) {
      prims.push_back(tiled(make_prim(Shape::kCylinder, at(lx, 0.40, 0.22), a, {0.06, 0.06, 0.22},
                                      make_label(SyntheticLabel::kBody, i)),
                            cloth, leg_tint, 0.5, offset));
    }
    prims.push_back(solid(make_prim(Shape::kBox, at(0, -0.02, 0.2), a, {0.2, 0.2, 0.2},
                                    make_label(SyntheticLabel::kBox, 200 + i)),
                          {60, 60, 70}));
  }
  const double arm_len = 0.58;
  for (double lx : {-0.245, 0.245}) {
    prims.push_back(
        tiled(make_prim(Shape::kCylinder, at(lx, 0, z_shoulder - 0.02 - arm_len / 2), a,
                        {0.045, 0.05, arm_len / 2}, make_label(SyntheticLabel::kBody, i)),
              cloth, tint, 0.5, offset));
    prims.push_back(solid(make_prim(Shape::kEllipsoid, at(lx, 0, z_shoulder - arm_len - 0.07), a,
                                    {0.035, 0.025, 0.08}, make_label(SyntheticLabel::kHand, i)),
                          skin));
  }
}

Camera make_camera(const SyntheticSceneOptions& o, double x_offset) {
  Camera c;
  const double ct = std::cos(o.tilt_rad), st = std::sin(o.tilt_rad);
  c.right = {1, 0, 0};
  c.forward = {0, ct, -st};
  c.down = {0, -st, -ct};
  c.center = {x_offset, 0, o.camera_height_m};
  c.f = o.focal_px;
  c.cx = (o.image_size.width - 1) / 2.0;
  c.cy = (o.image_size.height - 1) / 2.0;
  return c;
}

cv::Vec3d world_to_left(const Camera& c, const cv::Vec3d& p) {
  const cv::Vec3d q = p - c.center;
  return {q.dot(c.right), q.dot(c.down), q.dot(c.forward)};
}
cv::Vec3d left_to_world(const Camera& c, const cv::Vec3d& p) {
  return c.center + p[0] * c.right + p[1] * c.down + p[2] * c.forward;
}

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
  for (const auto& f : files) images.push_back(load_image(f, ImageMode::kColor));
  return images;
}

}  // namespace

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
  }
  for (size_t i = 0; i < posters.size(); ++i) {
    const SyntheticPoster& p = posters[i];
    const std::string n = "posters[" + std::to_string(i) + "].";
    require_option(p.bottom_m >= 0, n + "bottom_m", str(p.bottom_m), ">= 0");
    require_option(p.width_m >= 0.05 && p.width_m <= 5, n + "width_m", str(p.width_m), "0.05..5");
    require_option(p.height_m >= 0.05 && p.height_m <= 5, n + "height_m", str(p.height_m),
                   "0.05..5");
    require_option(p.image_index >= 0, n + "image_index", std::to_string(p.image_index), ">= 0");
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

SyntheticScene render_scene(const SyntheticSceneOptions& o, const SyntheticTextures& tex) {
  o.validate();
  if (tex.heads.empty() || tex.posters.empty() || tex.surfaces.empty()) {
    throw Error("render_scene: the textures are not loaded (load_synthetic_textures)");
  }
  Stopwatch watch;
  const Camera left_cam = make_camera(o, 0.0);
  const Camera right_cam = make_camera(o, o.baseline_m);

  std::vector<Primitive> prims;
  const auto& surf = tex.surfaces;
  // Floor and walls as big slabs.
  const double W = o.room_half_width_m, D = o.room_depth_m, H = 4.0;
  prims.push_back(tiled(make_prim(Shape::kBox, {0, D / 2, -0.05}, 0, {W + 1, D / 2 + 1, 0.05},
                                  make_label(SyntheticLabel::kFloor, 0)),
                        surf[0 % surf.size()], {1, 1, 1}, o.texture_tile_m, {0.3, 0.1, 0}));
  prims.push_back(tiled(make_prim(Shape::kBox, {0, D + 0.05, H / 2}, 0, {W + 1, 0.05, H / 2},
                                  make_label(SyntheticLabel::kWall, 0)),
                        surf[1 % surf.size()], {1, 1, 1}, o.texture_tile_m, {0, 0, 0}));
  for (int side : {-1, 1}) {
    prims.push_back(
        tiled(make_prim(Shape::kBox, {side * (W + 0.05), D / 2, H / 2}, 0, {0.05, D / 2 + 1, H / 2},
                        make_label(SyntheticLabel::kWall, side < 0 ? 1 : 2)),
              surf[2 % surf.size()], {0.9f, 0.95f, 1.0f}, o.texture_tile_m, {0, 0.4, 0}));
  }
  for (size_t i = 0; i < o.boxes.size(); ++i) {
    const SyntheticBox& b = o.boxes[i];
    prims.push_back(
        tiled(make_prim(Shape::kBox, {b.floor_xy_m.x, b.floor_xy_m.y, b.size_m[2] / 2}, b.yaw_rad,
                        b.size_m * 0.5, make_label(SyntheticLabel::kBox, static_cast<int>(i))),
              surf[static_cast<size_t>(b.texture_index) % surf.size()], {1, 1, 1}, 0.7, {0, 0, 0}));
  }
  for (size_t i = 0; i < o.posters.size(); ++i) {
    const SyntheticPoster& p = o.posters[i];
    Primitive s =
        make_prim(Shape::kBox, {p.floor_xy_m.x, p.floor_xy_m.y, p.bottom_m + p.height_m / 2},
                  facing_alpha(p.floor_xy_m, p.yaw_rad), {p.width_m / 2, 0.01, p.height_m / 2},
                  make_label(SyntheticLabel::kPoster, static_cast<int>(i)));
    s.material = Material::kPicture;
    const auto& set = p.group_photo ? tex.posters : tex.heads;
    s.image = &set[static_cast<size_t>(p.image_index) % set.size()];
    prims.push_back(s);
  }
  for (size_t i = 0; i < o.people.size(); ++i) {
    add_person(o.people[i], static_cast<int>(i), tex, prims);
  }

  SyntheticScene scene;
  const cv::Size size = o.image_size;
  scene.rig = make_rectified_rig(size, o.focal_px, {left_cam.cx, left_cam.cy}, o.baseline_m);
  // Floor z = 0 in the world: n_left = (right.z, down.z, forward.z), n.x + h = 0.
  const cv::Vec3d n_left(left_cam.right[2], left_cam.down[2], left_cam.forward[2]);
  scene.rig.floor_plane = cv::Vec4d(n_left[0], n_left[1], n_left[2], o.camera_height_m);
  scene.rig.camera_height = o.camera_height_m;

  cv::Mat left_f(size, CV_32FC3), right_f(size, CV_32FC3);
  scene.depth.create(size, CV_32FC1);
  scene.labels.create(size, CV_16UC1);
  const Renderer renderer(prims);
  {
    std::vector<std::thread> pool;
    const int n = o.threads;
    for (int k = 0; k < n; ++k) {
      pool.emplace_back([&, k] {
        // Interleaved bands balance the load (the top rows are cheaper than the bottom ones).
        for (int r0 = k * 8; r0 < size.height; r0 += 8 * n) {
          const int r1 = std::min(r0 + 8, size.height);
          renderer.render_rows(left_cam, r0, r1, o.light_ambient, left_f, &scene.depth,
                               &scene.labels);
          renderer.render_rows(right_cam, r0, r1, o.light_ambient, right_f, nullptr, nullptr);
        }
      });
    }
    for (auto& t : pool) t.join();
  }
  cv::RNG rng(o.seed);
  for (cv::Mat* img : {&left_f, &right_f}) {
    if (o.noise_sigma > 0) {
      cv::Mat noise(size, CV_32FC3);
      rng.fill(noise, cv::RNG::NORMAL, 0.0, o.noise_sigma);
      *img += noise;
    }
  }
  left_f.convertTo(scene.left, CV_8UC3);
  right_f.convertTo(scene.right, CV_8UC3);
  const double fb = o.focal_px * o.baseline_m;
  scene.disparity.create(size, CV_32FC1);
  for (int v = 0; v < size.height; ++v) {
    const float* z = scene.depth.ptr<float>(v);
    float* d = scene.disparity.ptr<float>(v);
    for (int u = 0; u < size.width; ++u) {
      d[u] = std::isfinite(z[u]) && z[u] > 0 ? static_cast<float>(fb / static_cast<double>(z[u]))
                                             : std::numeric_limits<float>::infinity();
    }
  }

  // Ground truth per head: centre, projected box, visible and unoccluded pixel counts.
  const cv::Rect frame(0, 0, size.width, size.height);
  for (size_t i = 0; i < o.people.size(); ++i) {
    const auto it = std::find_if(prims.begin(), prims.end(), [&](const Primitive& s) {
      return s.label == make_label(SyntheticLabel::kHead, static_cast<int>(i));
    });
    assert(it != prims.end());
    const Primitive& head = *it;
    SyntheticHead h;
    h.person = static_cast<int>(i);
    h.center_left = world_to_left(left_cam, head.center);
    double u0 = kInf, v0 = kInf, u1 = -kInf, v1 = -kInf;
    bool any = false;
    for (int a = 0; a < 36; ++a) {
      for (int b = -8; b <= 8; ++b) {
        const double th = a * kPi / 18, ph = b * kPi / 16;
        const cv::Vec3d local(head.half[0] * std::cos(ph) * std::cos(th),
                              head.half[1] * std::cos(ph) * std::sin(th),
                              head.half[2] * std::sin(ph));
        const cv::Vec3d p = world_to_left(left_cam, head.center + to_world_dir(head, local));
        if (p[2] <= 0.05) continue;
        const double pu = left_cam.cx + left_cam.f * p[0] / p[2];
        const double pv = left_cam.cy + left_cam.f * p[1] / p[2];
        u0 = std::min(u0, pu);
        u1 = std::max(u1, pu);
        v0 = std::min(v0, pv);
        v1 = std::max(v1, pv);
        any = true;
      }
    }
    if (any) {
      const cv::Rect box(
          cv::Point(static_cast<int>(std::floor(u0)), static_cast<int>(std::floor(v0))),
          cv::Point(static_cast<int>(std::ceil(u1)) + 1, static_cast<int>(std::ceil(v1)) + 1));
      h.box_left = box & frame;
      for (int v = h.box_left.y; v < h.box_left.br().y; ++v) {
        for (int u = h.box_left.x; u < h.box_left.br().x; ++u) {
          const cv::Vec3d d =
              cv::normalize(left_cam.forward + ((u - left_cam.cx) / left_cam.f) * left_cam.right +
                            ((v - left_cam.cy) / left_cam.f) * left_cam.down);
          double t;
          cv::Vec3d n;
          if (intersect_local(head, to_local(head, left_cam.center - head.center),
                              to_local(head, d), t, n)) {
            ++h.projected_pixels;
          }
          if (scene.labels.at<std::uint16_t>(v, u) == head.label) ++h.visible_pixels;
        }
      }
    }
    h.visible_fraction =
        h.projected_pixels > 0 ? static_cast<double>(h.visible_pixels) / h.projected_pixels : 0.0;
    if (h.center_left[2] > 0) {
      const double cu = left_cam.cx + left_cam.f * h.center_left[0] / h.center_left[2];
      const double cv = left_cam.cy + left_cam.f * h.center_left[1] / h.center_left[2];
      h.in_image = cu >= 0 && cu < size.width && cv >= 0 && cv < size.height;
    }
    scene.heads.push_back(h);
  }
  for (size_t i = 0; i < o.posters.size(); ++i) {
    SyntheticPosterTruth t;
    t.poster = static_cast<int>(i);
    cv::Mat mask = scene.labels == make_label(SyntheticLabel::kPoster, static_cast<int>(i));
    t.visible_pixels = cv::countNonZero(mask);
    if (t.visible_pixels > 0) t.box_left = cv::boundingRect(mask);
    scene.posters.push_back(t);
  }
  scene.render_ms = watch.elapsed_ms();
  return scene;
}

SyntheticSceneOptions random_scene_options(const RandomSceneOptions& ro, std::uint64_t seed,
                                           const SyntheticTextures& tex) {
  ro.validate();
  std::mt19937_64 rng(seed);
  const auto uni = [&](double a, double b) {
    return std::uniform_real_distribution<double>(a, b)(rng);
  };
  const auto pick = [&](int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); };
  SyntheticSceneOptions o = ro.base;
  o.people.clear();
  o.posters.clear();
  o.boxes.clear();
  o.seed = seed;
  const Camera cam = make_camera(o, 0.0);
  const double w = o.image_size.width, h = o.image_size.height;
  std::vector<cv::Point2d> taken;
  const auto free_at = [&](cv::Point2d xy, double gap) {
    if (std::abs(xy.x) > o.room_half_width_m - 0.4 || xy.y > o.room_depth_m - 0.6 || xy.y < 0.3) {
      return false;
    }
    return std::all_of(taken.begin(), taken.end(),
                       [&](cv::Point2d q) { return cv::norm(q - xy) >= gap; });
  };
  // A point at depth z in the left frame, at image column u, whose world height is z_world.
  const auto place = [&](double depth, double u, double z_world) {
    const double y =
        (o.camera_height_m - z_world - depth * std::sin(o.tilt_rad)) / std::cos(o.tilt_rad);
    const cv::Vec3d p_left((u - cam.cx) * depth / cam.f, y, depth);
    return std::make_pair(p_left, left_to_world(cam, p_left));
  };
  const auto in_view = [&](const cv::Vec3d& p_left, double half_w, double half_h) {
    const double pu = cam.cx + cam.f * p_left[0] / p_left[2];
    const double pv = cam.cy + cam.f * p_left[1] / p_left[2];
    const double ru = cam.f * half_w / p_left[2], rv = cam.f * half_h / p_left[2];
    return pu - ru >= 2 && pu + ru < w - 2 && pv - rv >= 2 && pv + rv < h - 2;
  };
  const int n_people = pick(ro.min_people, ro.max_people);
  for (int k = 0; k < n_people; ++k) {
    for (int attempt = 0; attempt < 300; ++attempt) {
      SyntheticPerson p;
      p.sitting = uni(0, 1) < ro.sitting_probability;
      p.height_m = p.sitting ? uni(1.20, 1.38) : uni(1.58, 1.92);
      p.head_width_m = uni(0.16, 0.20);
      p.head_height_m = uni(0.22, 0.25);
      p.head_depth_m = uni(0.19, 0.23);
      p.yaw_rad = uni(-ro.max_yaw_rad, ro.max_yaw_rad);
      const double depth = uni(ro.min_head_depth_m, ro.max_head_depth_m);
      const auto [p_left, p_world] =
          place(depth, uni(0.08 * w, 0.92 * w), p.height_m - p.head_height_m / 2);
      if (!in_view(p_left, 0.13, 0.16)) continue;
      const cv::Point2d xy(p_world[0], p_world[1]);
      if (!free_at(xy, 0.65)) continue;
      p.floor_xy_m = xy;
      p.face_index = pick(0, static_cast<int>(tex.heads.size()) - 1);
      p.clothes_index = pick(0, static_cast<int>(tex.surfaces.size()) - 1);
      p.clothes_tint =
          cv::Vec3b(static_cast<uchar>(pick(60, 255)), static_cast<uchar>(pick(60, 255)),
                    static_cast<uchar>(pick(60, 255)));
      const int g = pick(10, 90);
      p.hair_bgr = cv::Vec3b(static_cast<uchar>(g * 0.7), static_cast<uchar>(g * 0.85),
                             static_cast<uchar>(g));
      taken.push_back(xy);
      o.people.push_back(p);
      break;
    }
  }
  const int n_posters = pick(ro.min_posters, ro.max_posters);
  for (int k = 0; k < n_posters; ++k) {
    for (int attempt = 0; attempt < 300; ++attempt) {
      SyntheticPoster p;
      p.group_photo = uni(0, 1) < 0.25;
      p.width_m = p.group_photo ? uni(0.8, 1.4) : uni(0.2, 0.45);
      p.height_m = p.width_m * (p.group_photo ? 0.75 : 1.3);
      p.bottom_m = uni(0.9, 1.6);
      p.yaw_rad = uni(-0.5, 0.5);
      p.image_index = pick(0, 1000);
      const double depth = uni(std::max(1.2, ro.min_head_depth_m), ro.max_head_depth_m + 1.0);
      const auto [p_left, p_world] =
          place(depth, uni(0.1 * w, 0.9 * w), p.bottom_m + p.height_m / 2);
      if (!in_view(p_left, p.width_m / 2, p.height_m / 2)) continue;
      const cv::Point2d xy(p_world[0], p_world[1]);
      if (!free_at(xy, 0.8)) continue;
      p.floor_xy_m = xy;
      taken.push_back(xy);
      o.posters.push_back(p);
      break;
    }
  }
  const int n_boxes = pick(ro.min_boxes, ro.max_boxes);
  for (int k = 0; k < n_boxes; ++k) {
    for (int attempt = 0; attempt < 100; ++attempt) {
      SyntheticBox b;
      b.size_m = {uni(0.4, 1.2), uni(0.4, 1.0), uni(0.5, 1.3)};
      b.floor_xy_m = {uni(-o.room_half_width_m + 0.8, o.room_half_width_m - 0.8),
                      uni(2.0, o.room_depth_m - 0.8)};
      b.yaw_rad = uni(-0.6, 0.6);
      b.texture_index = pick(0, 100);
      if (!free_at(b.floor_xy_m, 1.2)) continue;
      taken.push_back(b.floor_xy_m);
      o.boxes.push_back(b);
      break;
    }
  }
  return o;
}

}  // namespace headloc
