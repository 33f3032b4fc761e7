// The ray-cast half of the synthetic-scene renderer: analytic primitives (boxes, ellipsoids,
// elliptic cylinders with caps) in local frames, their materials, and the row loop per view.
#include <algorithm>
#include <cmath>

#include "render_internal.h"

namespace headloc::render {

cv::Matx33d rot_z(double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

cv::Matx33d rot_pitch_forward(double pitch) {
  // Columns: local x stays; local y (forward) tips down; local z (up) tips forward.
  const double c = std::cos(pitch), s = std::sin(pitch);
  return {1, 0, 0, 0, c, s, 0, -s, c};
}

cv::Matx33d rot_to_axis(const cv::Vec3d& axis) {
  const cv::Vec3d z = cv::normalize(axis);
  const cv::Vec3d helper = std::abs(z[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0);
  const cv::Vec3d x = cv::normalize(helper - helper.dot(z) * z);
  const cv::Vec3d y = z.cross(x);
  return {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
}

Primitive make_prim_rot(Shape shape, const cv::Vec3d& center, const cv::Matx33d& rot,
                        const cv::Vec3d& half, std::uint16_t label) {
  Primitive s;
  s.shape = shape;
  s.center = center;
  s.rot = rot;
  s.half = half;
  s.bound_radius = cv::norm(half) * 1.0001;
  s.label = label;
  return s;
}

Primitive make_prim(Shape shape, const cv::Vec3d& center, double yaw, const cv::Vec3d& half,
                    std::uint16_t label) {
  return make_prim_rot(shape, center, rot_z(yaw), half, label);
}

Primitive make_limb(const cv::Vec3d& a, const cv::Vec3d& b, double rx, double ry,
                    std::uint16_t label) {
  return make_prim_rot(Shape::kCylinder, (a + b) * 0.5, rot_to_axis(b - a),
                       {rx, ry, cv::norm(b - a) / 2}, label);
}

Primitive tiled(Primitive s, const cv::Mat& image, const cv::Vec3f& tint, double tile,
                const cv::Vec3d& offset) {
  s.material = Material::kTiled;
  s.image = &image;
  s.tint = tint;
  s.tile_m = tile;
  s.tex_offset = offset;
  return s;
}

Primitive solid(Primitive s, const cv::Vec3f& colour) {
  s.material = Material::kSolid;
  s.tint = colour;
  return s;
}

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

namespace {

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

struct Hit {
  double t = kInf;
  int primitive = -1;
  cv::Vec3d p_local, n_local;
};

// The nearest hit with t < t_max (none: primitive -1).
Hit trace(const std::vector<Primitive>& prims, const cv::Vec3d& o, const cv::Vec3d& d,
          double t_max = kInf) {
  Hit hit;
  hit.t = t_max;
  for (size_t i = 0; i < prims.size(); ++i) {
    const Primitive& s = prims[i];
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

}  // namespace

double first_hit(const std::vector<Primitive>& prims, const cv::Vec3d& o, const cv::Vec3d& d,
                 double t_max) {
  return trace(prims, o, d, t_max).t;
}

void ray_cast_rows(const std::vector<Primitive>& prims, const Camera& cam, const Lighting& light,
                   int row0, int row1, cv::Mat& colour, cv::Mat& depth, cv::Mat* labels) {
  for (int v = row0; v < row1; ++v) {
    auto* out = colour.ptr<cv::Vec3f>(v);
    float* z = depth.ptr<float>(v);
    for (int u = 0; u < colour.cols; ++u) {
      const cv::Vec3d d = cam.ray(u, v);
      const Hit hit = trace(prims, cam.center, d);
      if (hit.primitive < 0) {
        out[u] = {0, 0, 0};
        z[u] = std::numeric_limits<float>::infinity();
        if (labels) labels->at<std::uint16_t>(v, u) = 0;
        continue;
      }
      const Primitive& s = prims[static_cast<size_t>(hit.primitive)];
      const cv::Vec3f c = surface_colour(s, hit.p_local, hit.n_local);
      const cv::Vec3d n_world = to_world_dir(s, hit.n_local);
      const double shade =
          light.ambient + (1 - light.ambient) * std::max(0.0, n_world.dot(light.dir));
      out[u] = c * static_cast<float>(shade * light.gain);
      z[u] = static_cast<float>(hit.t * d.dot(cam.forward));
      if (labels) labels->at<std::uint16_t>(v, u) = s.label;
    }
  }
}

void ray_cast_over(const std::vector<Primitive>& prims, const Camera& cam, const Lighting& light,
                   const cv::Rect& area, cv::Mat& colour, cv::Mat& depth, cv::Mat* labels) {
  for (int v = area.y; v < area.br().y; ++v) {
    auto* out = colour.ptr<cv::Vec3f>(v);
    float* z = depth.ptr<float>(v);
    for (int u = area.x; u < area.br().x; ++u) {
      const cv::Vec3d d = cam.ray(u, v);
      const double along = d.dot(cam.forward);
      const double t_max = std::isfinite(z[u]) ? static_cast<double>(z[u]) / along : kInf;
      const Hit hit = trace(prims, cam.center, d, t_max);
      if (hit.primitive < 0) continue;  // the backdrop is nearer (or nothing is hit)
      const Primitive& s = prims[static_cast<size_t>(hit.primitive)];
      const cv::Vec3f c = surface_colour(s, hit.p_local, hit.n_local);
      const cv::Vec3d n_world = to_world_dir(s, hit.n_local);
      const double shade =
          light.ambient + (1 - light.ambient) * std::max(0.0, n_world.dot(light.dir));
      out[u] = c * static_cast<float>(shade * light.gain);
      z[u] = static_cast<float>(hit.t * along);
      if (labels) labels->at<std::uint16_t>(v, u) = s.label;
    }
  }
}

cv::Rect screen_bound(const std::vector<Primitive>& prims, std::size_t first, const Camera& cam,
                      cv::Size size) {
  const cv::Rect image(0, 0, size.width, size.height);
  double u0 = kInf, v0 = kInf, u1 = -kInf, v1 = -kInf;
  for (std::size_t i = first; i < prims.size(); ++i) {
    const Primitive& s = prims[i];
    const double r = s.bound_radius;
    const cv::Vec3d q = world_to_left(cam, s.center);
    if (q[2] - r * 1.7321 <= 0.05) return image;  // reaches behind the camera: everything
    for (int k = 0; k < 8; ++k) {
      const cv::Vec3d c = q + r * cv::Vec3d(k & 1 ? 1 : -1, k & 2 ? 1 : -1, k & 4 ? 1 : -1);
      const double u = cam.cx + cam.f * c[0] / c[2], v = cam.cy + cam.f * c[1] / c[2];
      u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
    }
  }
  if (!(u1 >= u0)) return {};
  const auto clampi = [](double x, int hi) {
    return static_cast<int>(std::clamp(x, -1.0, static_cast<double>(hi) + 1));
  };
  const cv::Rect box(
      cv::Point(clampi(std::floor(u0) - 1, size.width), clampi(std::floor(v0) - 1, size.height)),
      cv::Point(clampi(std::ceil(u1) + 2, size.width), clampi(std::ceil(v1) + 2, size.height)));
  return box & image;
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

Lighting lighting_of(const SyntheticSceneOptions& o) {
  return {cv::normalize(o.light_dir), o.light_ambient, o.brightness};
}

}  // namespace headloc::render
