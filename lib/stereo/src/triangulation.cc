#include "headloc/stereo/triangulation.h"

#include <cmath>
#include <fstream>
#include <limits>

#include <Eigen/Dense>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {

cv::Vec3d triangulate(const std::vector<cv::Matx34d>& projections,
                      const std::vector<cv::Point2d>& pixels) {
  if (projections.size() != pixels.size() || projections.size() < 2)
    throw Error("triangulate: need N >= 2 projections and as many pixels, got " +
                std::to_string(projections.size()) + " and " + std::to_string(pixels.size()));
  const int n = static_cast<int>(projections.size());
  // Eqs. 3-4 with p_<k> the k-th row's first three entries and p_<k4> its last:
  //   (u p_<3> - p_<1>) . x = p_<14> - u p_<34>,   (v p_<3> - p_<2>) . x = p_<24> - v p_<34>.
  Eigen::MatrixXd a(2 * n, 3);
  Eigen::VectorXd b(2 * n);
  for (int i = 0; i < n; ++i) {
    const cv::Matx34d& p = projections[static_cast<size_t>(i)];
    const double u = pixels[static_cast<size_t>(i)].x, v = pixels[static_cast<size_t>(i)].y;
    for (int c = 0; c < 3; ++c) {
      a(2 * i, c) = u * p(2, c) - p(0, c);
      a(2 * i + 1, c) = v * p(2, c) - p(1, c);
    }
    b(2 * i) = p(0, 3) - u * p(2, 3);
    b(2 * i + 1) = p(1, 3) - v * p(2, 3);
  }
  const Eigen::Vector3d x = a.colPivHouseholderQr().solve(b);
  return {x(0), x(1), x(2)};
}

double depth_from_disparity(const Rig& rig, double d) {
  if (!(d > 0) || !std::isfinite(d)) return std::numeric_limits<double>::infinity();
  return rig.focal_px() * rig.baseline_m() / d;
}

double disparity_from_depth(const Rig& rig, double z) {
  return rig.focal_px() * rig.baseline_m() / z;
}

cv::Vec3d point_from_disparity(const Rig& rig, double u, double v, double d) {
  const double z = depth_from_disparity(rig, d);
  const cv::Point2d c = rig.principal_point();
  const double f = rig.focal_px();
  return {(u - c.x) * z / f, (v - c.y) * z / f, z};
}

cv::Mat points_from_disparity(const Rig& rig, const cv::Mat& disparity) {
  CV_Assert(disparity.type() == CV_32FC1);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cv::Mat points(disparity.size(), CV_32FC3);
  const double fb = rig.focal_px() * rig.baseline_m(), f = rig.focal_px();
  const cv::Point2d c = rig.principal_point();
  for (int y = 0; y < disparity.rows; ++y) {
    const float* d = disparity.ptr<float>(y);
    cv::Vec3f* p = points.ptr<cv::Vec3f>(y);
    for (int x = 0; x < disparity.cols; ++x) {
      if (!(d[x] > 0) || !std::isfinite(d[x])) {
        p[x] = {nan, nan, nan};
        continue;
      }
      const double z = fb / static_cast<double>(d[x]);
      p[x] = cv::Vec3f(static_cast<float>((x - c.x) * z / f), static_cast<float>((y - c.y) * z / f),
                       static_cast<float>(z));
    }
  }
  return points;
}

size_t write_ply(const std::filesystem::path& path, const cv::Mat& points, const cv::Mat& bgr) {
  CV_Assert(points.type() == CV_32FC3);
  if (!bgr.empty() && (bgr.size() != points.size() || bgr.type() != CV_8UC3))
    throw Error("write_ply: colour image must be BGR of the points' size");
  size_t count = 0;
  for (int y = 0; y < points.rows; ++y)
    for (int x = 0; x < points.cols; ++x)
      count += std::isfinite(points.at<cv::Vec3f>(y, x)[2]) ? 1 : 0;
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out << "ply\nformat binary_little_endian 1.0\ncomment headloc point cloud, metres, left "
           "rectified camera frame (x right, y down, z forward)\nelement vertex "
        << count
        << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty "
           "uchar green\nproperty uchar blue\nend_header\n";
    for (int y = 0; y < points.rows; ++y) {
      for (int x = 0; x < points.cols; ++x) {
        const cv::Vec3f& p = points.at<cv::Vec3f>(y, x);
        if (!std::isfinite(p[2])) continue;
        out.write(reinterpret_cast<const char*>(&p[0]), 3 * sizeof(float));
        const cv::Vec3b c = bgr.empty() ? cv::Vec3b(255, 255, 255) : bgr.at<cv::Vec3b>(y, x);
        const unsigned char rgb[3] = {c[2], c[1], c[0]};
        out.write(reinterpret_cast<const char*>(rgb), 3);
      }
    }
    out.flush();
    if (!out) throw FileError(path, "write failed");
  });
  return count;
}

}  // namespace headloc
