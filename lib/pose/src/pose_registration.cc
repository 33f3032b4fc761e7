#include "headloc/pose/pose_registration.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <limits>
#include <string>

#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

cv::Matx33d rot_x(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {1, 0, 0, 0, c, -s, 0, s, c};
}
cv::Matx33d rot_y(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {c, 0, s, 0, 1, 0, -s, 0, c};
}
cv::Matx33d rot_z(double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

// Columns: lateral, forward (head to camera), up; camera coordinates.
cv::Matx33d reference_frame(const cv::Vec3d& c) {
  const double n = cv::norm(c);
  if (!(n > 0)) throw Error("pose registration: a head centre at the camera");
  const cv::Vec3d fwd = -c / n;
  cv::Vec3d up(0, -1, 0);
  up -= fwd * up.dot(fwd);
  up /= cv::norm(up);
  const cv::Vec3d lat = fwd.cross(up);
  return {lat[0], fwd[0], up[0], lat[1], fwd[1], up[1], lat[2], fwd[2], up[2]};
}

// Rodrigues: exp([w]x) and its inverse (the rotation vector of r, angle below pi).
cv::Matx33d exp_so3(const cv::Vec3d& w) {
  const double a = cv::norm(w);
  const cv::Matx33d k(0, -w[2], w[1], w[2], 0, -w[0], -w[1], w[0], 0);
  if (a < 1e-12) return cv::Matx33d::eye() + k;
  return cv::Matx33d::eye() + (std::sin(a) / a) * k + ((1 - std::cos(a)) / (a * a)) * (k * k);
}
cv::Vec3d log_so3(const cv::Matx33d& r) {
  const double c = std::clamp((r(0, 0) + r(1, 1) + r(2, 2) - 1) / 2, -1.0, 1.0);
  const double a = std::acos(c);
  const cv::Vec3d v(r(2, 1) - r(1, 2), r(0, 2) - r(2, 0), r(1, 0) - r(0, 1));
  if (a < 1e-9) return 0.5 * v;
  return (a / (2 * std::sin(a))) * v;
}

double tukey_weight(double r, double c) {
  const double u = r / c;
  if (std::abs(u) >= 1) return 0.0;
  const double t = 1 - u * u;
  return t * t;
}
// Tukey's rho / (c^2 / 6): 0..1.
double tukey_loss(double r, double c) {
  const double u = r / c;
  if (std::abs(u) >= 1) return 1.0;
  const double t = 1 - u * u;
  return 1 - t * t * t;
}

}  // namespace

cv::Matx33d pose_rotation_in_camera(const cv::Vec3d& center_left, const cv::Vec3d& angles_deg) {
  return reference_frame(center_left) * rot_z(angles_deg[0] * kDeg) * rot_x(angles_deg[1] * kDeg) *
         rot_y(angles_deg[2] * kDeg);
}

cv::Vec3d pose_angles_from_rotation(const cv::Vec3d& center_left, const cv::Matx33d& rotation) {
  // R = Rz(a) Rx(b) Ry(g): R(2,1) = sin b, R(0,1) = -sin a cos b, R(1,1) = cos a cos b,
  // R(2,0) = -cos b sin g, R(2,2) = cos b cos g.
  const cv::Matx33d r = reference_frame(center_left).t() * rotation;
  const double b = std::asin(std::clamp(r(2, 1), -1.0, 1.0));
  const double a = std::atan2(-r(0, 1), r(1, 1));
  const double g = std::atan2(-r(2, 0), r(2, 2));
  return {a / kDeg, b / kDeg, g / kDeg};
}

HeadSurface head_surface_from_mesh(const std::vector<cv::Vec3f>& vertices,
                                   const std::vector<cv::Vec3i>& triangles, int stride) {
  if (stride < 1) throw Error("head surface: stride " + std::to_string(stride) + " < 1");
  const int n = static_cast<int>(vertices.size());
  std::vector<cv::Vec3d> normal(vertices.size(), cv::Vec3d(0, 0, 0));
  std::vector<char> used(vertices.size(), 0);
  for (const cv::Vec3i& t : triangles) {
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || t[k] >= n) {
        throw Error("head surface: triangle index " + std::to_string(t[k]) + " outside 0.." +
                    std::to_string(n - 1));
      }
    }
    const cv::Vec3d a(vertices[t[0]]), b(vertices[t[1]]), c(vertices[t[2]]);
    const cv::Vec3d area2 = (b - a).cross(c - a);  // length: twice the area
    for (int k = 0; k < 3; ++k) {
      normal[t[k]] += area2;
      used[t[k]] = 1;
    }
  }
  HeadSurface s;
  for (int i = 0; i < n; i += stride) {
    const double len = cv::norm(normal[i]);
    if (!used[i] || !(len > 0)) continue;
    s.points.push_back(vertices[i]);
    s.normals.emplace_back(normal[i] / len);
  }
  return s;
}

HeadDistanceField::HeadDistanceField(const HeadSurface& surface, double voxel_m, double band_m)
    : voxel_(voxel_m), band_m_(band_m) {
  require_option(voxel_m >= 0.001 && voxel_m <= 0.02, "voxel_m", std::to_string(voxel_m),
                 "0.001..0.02");
  require_option(band_m >= voxel_m && band_m <= 0.1, "band_m", std::to_string(band_m),
                 "voxel_m..0.1");
  if (surface.points.empty() || surface.points.size() != surface.normals.size()) {
    throw Error("head distance field: an empty surface or normals missing");
  }
  cv::Vec3d lo(1e9, 1e9, 1e9), hi(-1e9, -1e9, -1e9);
  for (const cv::Vec3f& p : surface.points) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], static_cast<double>(p[k]));
      hi[k] = std::max(hi[k], static_cast<double>(p[k]));
    }
  }
  origin_ = lo - cv::Vec3d(band_m, band_m, band_m) - cv::Vec3d(voxel_m, voxel_m, voxel_m);
  const auto cells = [&](int k) {
    return static_cast<int>(std::ceil((hi[k] - lo[k] + 2 * band_m + 2 * voxel_m) / voxel_m)) + 1;
  };
  nx_ = cells(0);
  ny_ = cells(1);
  nz_ = cells(2);
  const size_t total = static_cast<size_t>(nx_) * ny_ * nz_;
  const auto cell_index = [this](int x, int y, int z) {
    return (static_cast<size_t>(z) * ny_ + y) * nx_ + x;
  };
  std::vector<float> best(total, std::numeric_limits<float>::infinity());
  std::vector<int> nearest(total, -1);
  const int reach = static_cast<int>(std::ceil(band_m / voxel_m));
  const double band2 = band_m * band_m;
  for (size_t i = 0; i < surface.points.size(); ++i) {
    const cv::Vec3d p(surface.points[i]);
    const cv::Vec3d g = (p - origin_) / voxel_;
    const int cx = static_cast<int>(std::lround(g[0])), cy = static_cast<int>(std::lround(g[1]));
    const int cz = static_cast<int>(std::lround(g[2]));
    for (int z = std::max(0, cz - reach); z <= std::min(nz_ - 1, cz + reach); ++z) {
      for (int y = std::max(0, cy - reach); y <= std::min(ny_ - 1, cy + reach); ++y) {
        for (int x = std::max(0, cx - reach); x <= std::min(nx_ - 1, cx + reach); ++x) {
          const cv::Vec3d q = origin_ + voxel_ * cv::Vec3d(x, y, z);
          const double d2 = (q - p).dot(q - p);
          const size_t idx = cell_index(x, y, z);
          if (d2 <= band2 && d2 < static_cast<double>(best[idx])) {
            best[idx] = static_cast<float>(d2);
            nearest[idx] = static_cast<int>(i);
          }
        }
      }
    }
  }
  // Cells without a surface point within the band: outside when connected to the grid's boundary
  // through such cells, inside otherwise.
  values_.assign(total, 0.0f);
  std::vector<char> outside(total, 0);
  std::deque<size_t> frontier;  // breadth-first flood fill of the outside cells
  const auto seed = [&](int x, int y, int z) {
    const size_t idx = cell_index(x, y, z);
    if (nearest[idx] < 0 && !outside[idx]) {
      outside[idx] = 1;
      frontier.push_back(idx);
    }
  };
  for (int z = 0; z < nz_; ++z) {
    for (int y = 0; y < ny_; ++y) {
      for (int x = 0; x < nx_; ++x) {
        if (x == 0 || y == 0 || z == 0 || x == nx_ - 1 || y == ny_ - 1 || z == nz_ - 1) {
          seed(x, y, z);
        }
      }
    }
  }
  while (!frontier.empty()) {
    const size_t idx = frontier.front();
    frontier.pop_front();
    const int x = static_cast<int>(idx % nx_), y = static_cast<int>((idx / nx_) % ny_);
    const int z = static_cast<int>(idx / (static_cast<size_t>(nx_) * ny_));
    if (x > 0) seed(x - 1, y, z);
    if (x < nx_ - 1) seed(x + 1, y, z);
    if (y > 0) seed(x, y - 1, z);
    if (y < ny_ - 1) seed(x, y + 1, z);
    if (z > 0) seed(x, y, z - 1);
    if (z < nz_ - 1) seed(x, y, z + 1);
  }
  for (int z = 0; z < nz_; ++z) {
    for (int y = 0; y < ny_; ++y) {
      for (int x = 0; x < nx_; ++x) {
        const size_t idx = cell_index(x, y, z);
        const int i = nearest[idx];
        if (i < 0) {
          values_[idx] = static_cast<float>(outside[idx] != 0 ? band_m : -band_m);
          continue;
        }
        const cv::Vec3d q = origin_ + voxel_ * cv::Vec3d(x, y, z);
        const double d = (q - cv::Vec3d(surface.points[i])).dot(cv::Vec3d(surface.normals[i]));
        values_[idx] = static_cast<float>(std::clamp(d, -band_m, band_m));
      }
    }
  }
}

double HeadDistanceField::distance(const cv::Vec3d& q, cv::Vec3d* gradient) const {
  if (gradient) *gradient = cv::Vec3d(0, 0, 0);
  if (values_.empty()) return band_m_;
  const cv::Vec3d g = (q - origin_) / voxel_;
  const double fx = std::floor(g[0]), fy = std::floor(g[1]), fz = std::floor(g[2]);
  if (!(fx >= 0 && fy >= 0 && fz >= 0 && fx < nx_ - 1 && fy < ny_ - 1 && fz < nz_ - 1)) {
    return band_m_;
  }
  const int x = static_cast<int>(fx), y = static_cast<int>(fy), z = static_cast<int>(fz);
  const double u = g[0] - fx, v = g[1] - fy, w = g[2] - fz;
  const size_t sy = static_cast<size_t>(nx_), sz = static_cast<size_t>(nx_) * ny_;
  const float* cell = values_.data() + z * sz + y * sy + x;
  const auto c = [cell](size_t i) { return static_cast<double>(cell[i]); };
  const double c000 = c(0), c100 = c(1), c010 = c(sy), c110 = c(sy + 1);
  const double c001 = c(sz), c101 = c(sz + 1), c011 = c(sz + sy), c111 = c(sz + sy + 1);
  const double c00 = c000 + u * (c100 - c000), c10 = c010 + u * (c110 - c010);
  const double c01 = c001 + u * (c101 - c001), c11 = c011 + u * (c111 - c011);
  const double c0 = c00 + v * (c10 - c00), c1 = c01 + v * (c11 - c01);
  if (gradient) {
    const double dx0 = (c100 - c000) + v * ((c110 - c010) - (c100 - c000));
    const double dx1 = (c101 - c001) + v * ((c111 - c011) - (c101 - c001));
    const double dx = dx0 + w * (dx1 - dx0);
    const double dy = (c10 - c00) + w * ((c11 - c01) - (c10 - c00));
    const double dz = c1 - c0;
    *gradient = cv::Vec3d(dx, dy, dz) / voxel_;
  }
  return c0 + w * (c1 - c0);
}

double head_surface_distance_reference(const HeadSurface& surface, const cv::Vec3d& q,
                                       double band_m) {
  double best = std::numeric_limits<double>::infinity();
  size_t at = 0;
  for (size_t i = 0; i < surface.points.size(); ++i) {
    const cv::Vec3d d = q - cv::Vec3d(surface.points[i]);
    const double d2 = d.dot(d);
    if (d2 < best) {
      best = d2;
      at = i;
    }
  }
  if (best > band_m * band_m) return std::numeric_limits<double>::quiet_NaN();  // sign unknown
  const double d = (q - cv::Vec3d(surface.points[at])).dot(cv::Vec3d(surface.normals[at]));
  return std::clamp(d, -band_m, band_m);
}

void PoseRegistrationOptions::validate() const {
  require_option(window_m >= 0.1 && window_m <= 0.6, "registration.window_m",
                 std::to_string(window_m), "0.1..0.6");
  require_option(max_depth_gap_m > 0 && max_depth_gap_m <= 1, "registration.max_depth_gap_m",
                 std::to_string(max_depth_gap_m), "(0, 1]");
  require_option(max_points >= 10 && max_points <= 100000, "registration.max_points",
                 std::to_string(max_points), "10..100000");
  require_option(min_points >= 6 && min_points <= max_points, "registration.min_points",
                 std::to_string(min_points), "6..max_points");
  require_option(iterations >= 0 && iterations <= 100, "registration.iterations",
                 std::to_string(iterations), "0..100");
  require_option(tukey_m > 0 && tukey_m <= 0.1, "registration.tukey_m", std::to_string(tukey_m),
                 "(0, 0.1]");
  require_option(scale > 0.5 && scale < 2, "registration.scale", std::to_string(scale), "0.5..2");
  require_option(coarse_tukey_m >= 0 && coarse_tukey_m <= 0.2, "registration.coarse_tukey_m",
                 std::to_string(coarse_tukey_m), "0..0.2");
  require_option(model_cost_weight >= 0, "registration.model_cost_weight",
                 std::to_string(model_cost_weight), ">= 0");
  require_option(rotation_prior >= 0, "registration.rotation_prior", std::to_string(rotation_prior),
                 ">= 0");
}

namespace {

struct Fit {
  cv::Matx33d rot;
  cv::Vec3d t;
  double cost = 0;
  int inliers = 0;
};

Fit fit_from(const std::vector<cv::Vec3d>& pts, const std::vector<double>& c_of,
             const HeadDistanceField& field, const PoseRegistrationOptions& o,
             const cv::Matx33d& rot0, const cv::Vec3d& t0) {
  Fit f{rot0, t0};
  const double s = o.scale;
  const auto evaluate = [&](Fit& fit) {
    double cost = 0;
    int in = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const cv::Vec3d q = fit.rot.t() * (pts[i] - fit.t) * (1 / s);
      const double r = field.distance(q) * s;
      cost += tukey_loss(r, c_of[i]);
      in += std::abs(r) < c_of[i] ? 1 : 0;
    }
    fit.cost = cost / static_cast<double>(pts.size());
    fit.inliers = in;
  };
  std::vector<double> c_now(c_of);
  const double coarse = o.coarse_tukey_m > 0 ? o.coarse_tukey_m / o.tukey_m : 1.0;
  for (int it = 0; it < o.iterations; ++it) {
    const double kc = it < o.iterations / 2 ? coarse : 1.0;
    for (size_t i = 0; i < c_of.size(); ++i) c_now[i] = c_of[i] * kc;
    cv::Matx66d h = cv::Matx66d::zeros();
    cv::Vec6d b(0, 0, 0, 0, 0, 0);
    double wsum = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const cv::Vec3d q = f.rot.t() * (pts[i] - f.t) * (1 / s);
      cv::Vec3d g;
      const double r = field.distance(q, &g) * s;
      const double w = tukey_weight(r, c_now[i]) / (c_now[i] * c_now[i]);
      if (w <= 0) continue;
      const cv::Vec3d jw = g.cross(q) * s;  // d r / d omega (head frame)
      const cv::Vec3d jt = -(f.rot * g);    // d r / d t (camera)
      const cv::Vec6d j(jw[0], jw[1], jw[2], jt[0], jt[1], jt[2]);
      h += w * (j * j.t());
      b += (w * r) * j;
      wsum += w;
    }
    if (wsum <= 0) break;
    // Levenberg damping and the optional rotation prior (towards the start: omega_total).
    for (int k = 0; k < 6; ++k) h(k, k) += 1e-3 * h(k, k) + 1e-12;
    if (o.rotation_prior > 0) {
      const cv::Vec3d w0 = log_so3(rot0.t() * f.rot);
      const double lam = o.rotation_prior * wsum;
      for (int k = 0; k < 3; ++k) {
        h(k, k) += lam;
        b[k] += lam * w0[k];
      }
    }
    cv::Vec6d step;
    if (!cv::solve(h, -b, step, cv::DECOMP_CHOLESKY)) break;
    f.rot = f.rot * exp_so3(cv::Vec3d(step[0], step[1], step[2]));
    f.t += cv::Vec3d(step[3], step[4], step[5]);
    if (cv::norm(step) < 1e-5) break;
  }
  evaluate(f);
  return f;
}

}  // namespace

std::optional<PoseRegistration> register_head_pose(
    const cv::Mat& disparity, const cv::Mat& measured, const PoseCamera& camera,
    const cv::Vec3d& center_left, const cv::Vec3d& start_deg, const HeadDistanceField& field,
    const PoseRegistrationOptions& o, const HeadSurface* surface) {
  o.validate();
  if (disparity.type() != CV_32FC1) throw Error("pose registration: disparity must be CV_32FC1");
  if (!measured.empty() && (measured.type() != CV_8UC1 || measured.size() != disparity.size())) {
    throw Error("pose registration: measured must be CV_8UC1 of the disparity's size");
  }
  if (field.empty()) throw Error("pose registration: no distance field");
  if (!(center_left[2] > 0)) return std::nullopt;
  const double f = camera.focal_px, fb = camera.focal_px * camera.baseline_m;
  const double zc = center_left[2];
  const double half = 0.5 * o.window_m * f / zc;
  const double uc = camera.principal_px.x + f * center_left[0] / zc;
  const double vc = camera.principal_px.y + f * center_left[1] / zc;
  const int u0 = std::max(0, static_cast<int>(std::floor(uc - half)));
  const int u1 = std::min(disparity.cols - 1, static_cast<int>(std::ceil(uc + half)));
  const int v0 = std::max(0, static_cast<int>(std::floor(vc - half)));
  const int v1 = std::min(disparity.rows - 1, static_cast<int>(std::ceil(vc + half)));
  if (u0 > u1 || v0 > v1) return std::nullopt;
  // Subsample on a grid: the stride that leaves about max_points of the window's pixels when
  // all are measured is refined once from the share actually measured.
  const auto collect = [&](int stride, std::vector<cv::Vec3d>& pts) {
    pts.clear();
    for (int v = v0; v <= v1; v += stride) {
      const float* d = disparity.ptr<float>(v);
      const uchar* m = measured.empty() ? nullptr : measured.ptr<uchar>(v);
      for (int u = u0; u <= u1; u += stride) {
        if (m && m[u] == 0) continue;
        const double dv = static_cast<double>(d[u]);
        if (!(dv > 0) || !std::isfinite(dv)) continue;
        const double z = fb / dv;
        if (std::abs(z - zc) > o.max_depth_gap_m) continue;
        pts.emplace_back((u - camera.principal_px.x) * z / f, (v - camera.principal_px.y) * z / f,
                         z);
      }
    }
  };
  const double area = static_cast<double>(u1 - u0 + 1) * (v1 - v0 + 1);
  int stride = std::max(1, static_cast<int>(std::sqrt(area / o.max_points)));
  std::vector<cv::Vec3d> pts;
  collect(stride, pts);
  if (pts.size() > static_cast<size_t>(o.max_points)) {
    stride = static_cast<int>(std::ceil(stride * std::sqrt(pts.size() / double(o.max_points))));
    collect(stride, pts);
  } else if (stride > 1 && pts.size() < static_cast<size_t>(o.max_points) / 2) {
    stride = std::max(
        1, static_cast<int>(std::floor(stride * std::sqrt(pts.size() / double(o.max_points)))));
    collect(stride, pts);
  }
  if (pts.size() < static_cast<size_t>(o.min_points)) return std::nullopt;
  std::vector<double> c_of(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) c_of[i] = o.tukey_m * std::max(1.0, pts[i][2]);

  // The model-to-data check (with a surface): each of its points that faces the camera in the
  // fitted pose is projected into the disparity; where a depth was measured there, the Tukey
  // loss of (measured - model depth). A pose that puts head where the background was measured
  // pays the full loss there.
  const auto model_cost = [&](const Fit& fit) {
    double cost = 0;
    int n = 0;
    for (size_t i = 0; i < surface->points.size(); ++i) {
      const cv::Vec3d p = fit.t + o.scale * (fit.rot * cv::Vec3d(surface->points[i]));
      const cv::Vec3d nrm = fit.rot * cv::Vec3d(surface->normals[i]);
      if (!(p[2] > 0.1) || nrm.dot(p) > -0.2 * cv::norm(p)) continue;
      const int u = static_cast<int>(std::lround(camera.principal_px.x + f * p[0] / p[2]));
      const int v = static_cast<int>(std::lround(camera.principal_px.y + f * p[1] / p[2]));
      if (u < 0 || v < 0 || u >= disparity.cols || v >= disparity.rows) continue;
      if (!measured.empty() && measured.at<uchar>(v, u) == 0) continue;
      const double dv = static_cast<double>(disparity.at<float>(v, u));
      if (!(dv > 0) || !std::isfinite(dv)) continue;
      cost += tukey_loss(fb / dv - p[2], o.tukey_m * std::max(1.0, p[2]));
      ++n;
    }
    return n > 0 ? cost / n : 1.0;
  };
  Fit best;
  bool have = false;
  std::vector<double> starts{0.0};
  for (double y : o.yaw_starts_deg) {
    starts.push_back(y);
    starts.push_back(-y);
  }
  for (double dy : starts) {
    cv::Vec3d a = start_deg;
    a[0] += dy;
    Fit fit = fit_from(pts, c_of, field, o, pose_rotation_in_camera(center_left, a), center_left);
    if (surface != nullptr && o.model_cost_weight > 0) {
      fit.cost += o.model_cost_weight * model_cost(fit);
    }
    if (!have || fit.cost < best.cost) {
      best = fit;
      have = true;
    }
  }
  PoseRegistration r;
  r.center_left = best.t;
  r.angles_deg = pose_angles_from_rotation(best.t, best.rot);
  r.cost = best.cost;
  r.points = static_cast<int>(pts.size());
  r.inliers = best.inliers;
  return r;
}

}  // namespace headloc
