#include "headloc/head/floor_fit.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"

namespace headloc {
namespace {

std::string str(double v) { return fixed(v, 3); }

std::vector<Eigen::Vector3d> sample_points(const Rig& rig, const cv::Mat& disparity,
                                           const cv::Mat& valid, double max_depth_m) {
  const double f = rig.focal_px(), cx = rig.principal_point().x, cy = rig.principal_point().y;
  const double fb = f * rig.baseline_m();
  std::vector<Eigen::Vector3d> pts;
  for (int v = 4; v < disparity.rows; v += 8) {
    const float* d = disparity.ptr<float>(v);
    const std::uint8_t* ok = valid.empty() ? nullptr : valid.ptr<std::uint8_t>(v);
    for (int u = 4; u < disparity.cols; u += 8) {
      if (!std::isfinite(d[u]) || d[u] <= 0.0f || (ok && !ok[u])) continue;
      const double z = fb / static_cast<double>(d[u]);
      if (z > max_depth_m) continue;
      pts.emplace_back((u - cx) * z / f, (v - cy) * z / f, z);
    }
  }
  return pts;
}

// Up is the camera's -y side for a camera that is not upside down.
Eigen::Vector4d oriented(Eigen::Vector3d n, const Eigen::Vector3d& on_plane) {
  if (n.y() > 0) n = -n;
  return {n.x(), n.y(), n.z(), -n.dot(on_plane)};
}

double tilt_of(const Eigen::Vector4d& p) { return std::acos(std::clamp(-p.y(), -1.0, 1.0)); }

std::vector<Eigen::Vector3d> inliers_of(const std::vector<Eigen::Vector3d>& pts,
                                        const Eigen::Vector4d& p, double tol) {
  std::vector<Eigen::Vector3d> in;
  for (const Eigen::Vector3d& q : pts) {
    if (std::abs(p.head<3>().dot(q) + p[3]) < tol) in.push_back(q);
  }
  return in;
}

// Least squares on the inliers: the normal is the eigenvector of the smallest eigenvalue of
// their scatter (Eigen sorts them in increasing order).
Eigen::Vector4d refine(const std::vector<Eigen::Vector3d>& in) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& q : in) mean += q;
  mean /= static_cast<double>(in.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& q : in) scatter += (q - mean) * (q - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  return oriented(eig.eigenvectors().col(0), mean);
}

// Area of the inliers' convex hull in plane coordinates, square metres.
double hull_area(const std::vector<Eigen::Vector3d>& in, const Eigen::Vector4d& p) {
  const Eigen::Vector3d n = p.head<3>();
  const Eigen::Vector3d e1 = n.unitOrthogonal(), e2 = n.cross(e1);
  std::vector<cv::Point2f> flat;
  flat.reserve(in.size());
  for (const Eigen::Vector3d& q : in) {
    flat.emplace_back(static_cast<float>(q.dot(e1)), static_cast<float>(q.dot(e2)));
  }
  if (flat.size() < 3) return 0.0;
  std::vector<cv::Point2f> hull;
  cv::convexHull(flat, hull);
  return cv::contourArea(hull);
}

// The RANSAC search: the admissible plane (tilt in range, camera above it) with most inliers.
Eigen::Vector4d best_sample(const std::vector<Eigen::Vector3d>& pts, const FloorFitOptions& o,
                            int* best_inliers) {
  std::mt19937 rng(o.seed);
  std::uniform_int_distribution<size_t> pick(0, pts.size() - 1);
  Eigen::Vector4d best = Eigen::Vector4d::Zero();
  *best_inliers = 0;
  for (int it = 0; it < o.iterations; ++it) {
    const Eigen::Vector3d& a = pts[pick(rng)];
    const Eigen::Vector3d& b = pts[pick(rng)];
    const Eigen::Vector3d& c = pts[pick(rng)];
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-9) continue;
    const Eigen::Vector4d p = oriented(n.normalized(), a);
    const double tilt = tilt_of(p);
    if (tilt < o.min_tilt_rad || tilt > o.max_tilt_rad || p[3] <= 0) continue;
    int inliers = 0;
    for (const Eigen::Vector3d& q : pts) {
      inliers += std::abs(p.head<3>().dot(q) + p[3]) < o.tolerance_m ? 1 : 0;
    }
    if (inliers > *best_inliers) {
      *best_inliers = inliers;
      best = p;
    }
  }
  return best;
}

}  // namespace

void FloorFitOptions::validate() const {
  require_option(tolerance_m > 0, "tolerance_m", str(tolerance_m), "> 0");
  require_option(iterations >= 1 && iterations <= 100000, "iterations", std::to_string(iterations),
                 "1..100000");
  require_option(min_inliers >= 3, "min_inliers", std::to_string(min_inliers), ">= 3");
  require_option(min_inlier_share >= 0 && min_inlier_share <= 1, "min_inlier_share",
                 str(min_inlier_share), "0..1");
  require_option(min_area_m2 >= 0, "min_area_m2", str(min_area_m2), ">= 0");
  require_option(min_tilt_rad >= 0 && min_tilt_rad <= M_PI / 2, "min_tilt_rad", str(min_tilt_rad),
                 "0..pi/2");
  require_option(max_tilt_rad >= min_tilt_rad && max_tilt_rad <= M_PI / 2, "max_tilt_rad",
                 str(max_tilt_rad), "min_tilt_rad..pi/2");
  require_option(min_camera_height_m > 0, "min_camera_height_m", str(min_camera_height_m), "> 0");
  require_option(max_camera_height_m > min_camera_height_m, "max_camera_height_m",
                 str(max_camera_height_m), "> min_camera_height_m");
  require_option(max_below_share >= 0 && max_below_share <= 1, "max_below_share",
                 str(max_below_share), "0..1");
  require_option(below_margin_m > tolerance_m, "below_margin_m", str(below_margin_m),
                 "> tolerance_m");
  require_option(camera_height_tolerance_m > 0, "camera_height_tolerance_m",
                 str(camera_height_tolerance_m), "> 0");
  require_option(max_depth_m > 0, "max_depth_m", str(max_depth_m), "> 0");
}

FloorFit fit_floor(const Rig& rig, const cv::Mat& disparity, const FloorFitOptions& o,
                   const cv::Mat& valid) {
  FloorFit fit;
  if (disparity.empty() || disparity.type() != CV_32FC1) {
    fit.refused = "no float disparity";
    return fit;
  }
  const std::vector<Eigen::Vector3d> pts = sample_points(rig, disparity, valid, o.max_depth_m);
  fit.points = static_cast<int>(pts.size());
  const int needed = std::max(o.min_inliers, static_cast<int>(o.min_inlier_share * fit.points));
  if (fit.points < needed || pts.empty()) {
    fit.refused = "too few measured points (" + std::to_string(fit.points) + ")";
    return fit;
  }
  int best_inliers = 0;
  const Eigen::Vector4d best = best_sample(pts, o, &best_inliers);
  if (best_inliers < needed) {
    fit.inliers = best_inliers;
    fit.refused = "too few inliers (" + std::to_string(best_inliers) + " of " +
                  std::to_string(fit.points) + " points, " + std::to_string(needed) + " needed)";
    return fit;
  }
  const Eigen::Vector4d p = refine(inliers_of(pts, best, o.tolerance_m));
  const std::vector<Eigen::Vector3d> in = inliers_of(pts, p, o.tolerance_m);
  fit.inliers = static_cast<int>(in.size());
  fit.area_m2 = hull_area(in, p);
  fit.tilt_rad = tilt_of(p);
  fit.camera_height_m = p[3];
  int below = 0;
  for (const Eigen::Vector3d& q : pts) below += p.head<3>().dot(q) + p[3] < -o.below_margin_m;
  fit.below_share = static_cast<double>(below) / fit.points;
  if (fit.inliers < needed) {
    fit.refused = "too few inliers after refinement (" + std::to_string(fit.inliers) + ", " +
                  std::to_string(needed) + " needed)";
  } else if (fit.area_m2 < o.min_area_m2) {
    fit.refused =
        "too small (" + fixed(fit.area_m2, 2) + " m2, " + fixed(o.min_area_m2, 2) + " m2 needed)";
  } else if (fit.below_share > o.max_below_share) {
    fit.refused = "not the lowest surface (" + percent(fit.below_share) +
                  " of the points under it, " + percent(o.max_below_share) + " allowed)";
  } else if (fit.tilt_rad < o.min_tilt_rad || fit.tilt_rad > o.max_tilt_rad) {
    fit.refused = "tilt " + fixed(fit.tilt_rad, 3) + " rad outside " + fixed(o.min_tilt_rad, 3) +
                  ".." + fixed(o.max_tilt_rad, 3);
  } else if (p[3] < o.min_camera_height_m || p[3] > o.max_camera_height_m) {
    fit.refused = "camera " + fixed(p[3], 2) + " m above it, expected " +
                  fixed(o.min_camera_height_m, 2) + ".." + fixed(o.max_camera_height_m, 2) + " m";
  } else if (rig.camera_height &&
             std::abs(p[3] - *rig.camera_height) > o.camera_height_tolerance_m) {
    fit.refused = "camera " + fixed(p[3], 2) + " m above it, the rig says " +
                  fixed(*rig.camera_height, 2) + " m";
  }
  if (fit.refused.empty()) fit.plane = cv::Vec4d(p[0], p[1], p[2], p[3]);
  return fit;
}

std::optional<cv::Vec4d> fit_floor_plane(const Rig& rig, const cv::Mat& disparity,
                                         double tolerance_m, double max_tilt_rad, unsigned seed) {
  FloorFitOptions o;
  o.tolerance_m = tolerance_m;
  o.max_tilt_rad = max_tilt_rad;
  o.seed = seed;
  return fit_floor(rig, disparity, o).plane;
}

}  // namespace headloc
