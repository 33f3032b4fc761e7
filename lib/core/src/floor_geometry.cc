#include "headloc/core/floor_geometry.h"

#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"

namespace headloc {

namespace fs = std::filesystem;

cv::Vec3d triangulate_rectified(const Rig& rig, cv::Point2d left, cv::Point2d right) {
  const double d = left.x - right.x;
  if (!(d > 0)) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan, nan};
  }
  const double f = rig.focal_px(), b = rig.baseline_m();
  const cv::Point2d c = rig.principal_point();
  const double z = f * b / d;
  return {(left.x - c.x) * z / f, ((left.y + right.y) / 2 - c.y) * z / f, z};
}

PlaneFit fit_plane(const std::vector<cv::Vec3d>& points) {
  if (points.size() < 3)
    throw Error("fitting a plane: " + std::to_string(points.size()) + " points, expected >= 3");
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const cv::Vec3d& p : points) mean += Eigen::Vector3d(p[0], p[1], p[2]);
  mean /= static_cast<double>(points.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const cv::Vec3d& p : points) {
    const Eigen::Vector3d q = Eigen::Vector3d(p[0], p[1], p[2]) - mean;
    scatter += q * q.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  const Eigen::Vector3d& ev = eig.eigenvalues();  // ascending
  // Points on a line (or one point): the two smallest spreads are both ~0.
  if (!(ev[1] > 1e-12 * std::max(1.0, ev[2])))
    throw Error("fitting a plane: the " + std::to_string(points.size()) +
                " points lie on a line, expected points spanning a plane");
  Eigen::Vector3d n = eig.eigenvectors().col(0).normalized();
  double d = -n.dot(mean);
  if (d < 0) {
    n = -n;
    d = -d;
  }
  PlaneFit fit;
  fit.plane = cv::Vec4d(n[0], n[1], n[2], d);
  fit.points = static_cast<int>(points.size());
  double sum2 = 0;
  for (const cv::Vec3d& p : points) {
    const double e = std::abs(n[0] * p[0] + n[1] * p[1] + n[2] * p[2] + d);
    sum2 += e * e;
    fit.max_m = std::max(fit.max_m, e);
  }
  fit.rms_m = std::sqrt(sum2 / static_cast<double>(points.size()));
  return fit;
}

double plane_angle_deg(const cv::Vec4d& a, const cv::Vec4d& b) {
  const cv::Vec3d na = cv::normalize(cv::Vec3d(a[0], a[1], a[2]));
  const cv::Vec3d nb = cv::normalize(cv::Vec3d(b[0], b[1], b[2]));
  return std::acos(std::clamp(na.dot(nb), -1.0, 1.0)) * 180.0 / CV_PI;
}

double plane_tilt_deg(const cv::Vec4d& plane) {
  return plane_angle_deg(plane, cv::Vec4d(0, -1, 0, 0));
}

cv::Vec4d offset_plane(const cv::Vec4d& plane, double offset_m) {
  // Points x' = x + offset n satisfy n.x' + (d - offset) = 0.
  return {plane[0], plane[1], plane[2], plane[3] - offset_m};
}

void write_rig_floor(const fs::path& rig_file, const cv::Vec4d& plane, bool backup) {
  if (!(plane[3] > 0))
    throw Error("floor plane [" + std::to_string(plane[0]) + ", " + std::to_string(plane[1]) +
                ", " + std::to_string(plane[2]) + ", " + std::to_string(plane[3]) +
                "]: expected a plane below the camera (d > 0, its height)");
  Rig rig = read_rig(rig_file);
  rig.floor_plane = plane;
  rig.camera_height = plane[3];
  rig.validate();
  if (backup && fs::exists(rig_file)) {
    std::error_code ec;
    fs::copy_file(rig_file, fs::path(rig_file.string() + ".bak"),
                  fs::copy_options::overwrite_existing, ec);
    if (ec) throw FileError(rig_file.string() + ".bak", "cannot keep the backup: " + ec.message());
  }
  write_rig(rig, rig_file);
}

namespace {

// Projects a point of the left rectified frame into the left image; false behind the camera.
bool project_left(const Rig& rig, const cv::Vec3d& p, cv::Point2d& px) {
  if (p[2] < 0.05) return false;
  const cv::Vec4d h(p[0], p[1], p[2], 1.0);
  const cv::Vec3d q = rig.P1 * h;
  px = {q[0] / q[2], q[1] / q[2]};
  return std::isfinite(px.x) && std::isfinite(px.y) && std::abs(px.x) < 1e5 && std::abs(px.y) < 1e5;
}

void draw_floor_line(cv::Mat& image, const Rig& rig, const cv::Vec3d& a, const cv::Vec3d& b,
                     const cv::Scalar& colour, int thickness) {
  constexpr int kSteps = 80;
  cv::Point2d prev;
  bool have_prev = false;
  for (int i = 0; i <= kSteps; ++i) {
    const cv::Vec3d p = a + (b - a) * (static_cast<double>(i) / kSteps);
    cv::Point2d px;
    const bool ok = project_left(rig, p, px);
    if (ok && have_prev)
      cv::line(image, cv::Point(cvRound(prev.x * 16), cvRound(prev.y * 16)),
               cv::Point(cvRound(px.x * 16), cvRound(px.y * 16)), colour, thickness, cv::LINE_AA,
               4);
    prev = px;
    have_prev = ok;
  }
}

}  // namespace

void draw_floor_grid(cv::Mat& image, const Rig& rig, const cv::Vec4d& plane, double cell_m,
                     double extent_m, const cv::Scalar& colour) {
  require_option(image.type() == CV_8UC3, "floor grid image", std::to_string(image.type()),
                 "an 8-bit BGR image");
  require_option(cell_m > 0 && extent_m >= cell_m, "floor grid cell_m", std::to_string(cell_m),
                 "> 0 and at most extent_m");
  const cv::Vec3d n = cv::normalize(cv::Vec3d(plane[0], plane[1], plane[2]));
  const cv::Vec3d origin = -plane[3] * n;  // the camera's foot
  cv::Vec3d x = cv::Vec3d(1, 0, 0) - n[0] * n;
  if (cv::norm(x) < 1e-6) x = cv::Vec3d(0, 0, 1) - n[2] * n;
  x = cv::normalize(x);
  const cv::Vec3d y = n.cross(x);  // away from the camera for a camera looking ahead and down
  const int cells = static_cast<int>(std::floor(extent_m / cell_m + 1e-9));
  const double e = cells * cell_m;
  for (int i = -cells; i <= cells; ++i) {
    const double s = i * cell_m;
    const int thick = i == 0 ? 2 : 1;
    draw_floor_line(image, rig, origin + s * x, origin + s * x + e * y, colour, thick);
    if (i >= 0)
      draw_floor_line(image, rig, origin - e * x + s * y, origin + e * x + s * y, colour,
                      i == 0 ? 2 : 1);
  }
}

}  // namespace headloc
