#include "headloc/calib/rectification.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include <opencv2/calib3d.hpp>

#include "headloc/core/error.h"

namespace headloc {
namespace {

cv::Matx44d make_q(double f, double cx, double cy, double baseline_m) {
  return {1, 0, 0, -cx, 0, 1, 0, -cy, 0, 0, 0, f, 0, 0, 1.0 / baseline_m, 0};
}

// Pixel where the rectification maps pixel (u, v) of a raw image (distortion ignored).
cv::Point2d map_pixel(const cv::Matx33d& K_new, const cv::Matx33d& R, const cv::Matx33d& K,
                      cv::Point2d uv) {
  const cv::Vec3d p = K_new * R * K.inv() * cv::Vec3d(uv.x, uv.y, 1);
  return {p[0] / p[2], p[1] / p[2]};
}

}  // namespace

RectificationMethod parse_rectification_method(const std::string& text) {
  if (text == "fusiello") return RectificationMethod::kFusiello;
  if (text == "opencv") return RectificationMethod::kOpenCV;
  throw OptionError("rectification = " + text + ": expected fusiello or opencv");
}

std::string to_string(RectificationMethod method) {
  return method == RectificationMethod::kFusiello ? "fusiello" : "opencv";
}

Rectification rectify_fusiello(const cv::Matx33d& K1, const cv::Matx33d& K2, const cv::Matx33d& R,
                               const cv::Vec3d& T, cv::Size image_size) {
  const cv::Vec3d c2 = -(R.t() * T);  // right centre in the left frame; c1 = 0
  const double baseline = cv::norm(c2);
  assert(baseline > 0);
  const cv::Vec3d e1 = c2 / baseline;
  const cv::Vec3d k(0, 0, 1);  // old left optical axis in the left frame
  cv::Vec3d e2 = k.cross(e1);
  e2 /= cv::norm(e2);
  const cv::Vec3d e3 = e1.cross(e2);
  const cv::Matx33d r_rect(e1[0], e1[1], e1[2], e2[0], e2[1], e2[2], e3[0], e3[1], e3[2]);

  Rectification out;
  out.R1 = r_rect;
  out.R2 = r_rect * R.t();
  cv::Matx33d a = (K1 + K2) * 0.5;
  a(0, 1) = 0;
  // Square pixels (fx = fy), so that Q and the stereo module's one focal length hold.
  a(0, 0) = a(1, 1) = 0.5 * (a(0, 0) + a(1, 1));
  // Centre: the mean of both rectified image centres goes to the image centre.
  const cv::Point2d centre((image_size.width - 1) * 0.5, (image_size.height - 1) * 0.5);
  const cv::Point2d m1 = map_pixel(a, out.R1, K1, centre);
  const cv::Point2d m2 = map_pixel(a, out.R2, K2, centre);
  a(0, 2) += centre.x - 0.5 * (m1.x + m2.x);
  a(1, 2) += centre.y - 0.5 * (m1.y + m2.y);
  const double f = a(0, 0);
  out.P1 = cv::Matx34d(a(0, 0), 0, a(0, 2), 0, 0, a(1, 1), a(1, 2), 0, 0, 0, 1, 0);
  out.P2 = out.P1;
  out.P2(0, 3) = -f * baseline;
  out.Q = make_q(f, a(0, 2), a(1, 2), baseline);
  return out;
}

Rectification rectify_opencv(const cv::Matx33d& K1, const cv::Mat& D1, const cv::Matx33d& K2,
                             const cv::Mat& D2, const cv::Matx33d& R, const cv::Vec3d& T,
                             cv::Size image_size, double alpha) {
  cv::Mat r1, r2, p1, p2, q;
  cv::stereoRectify(cv::Mat(K1), D1, cv::Mat(K2), D2, image_size, cv::Mat(R), cv::Mat(T), r1, r2,
                    p1, p2, q, cv::CALIB_ZERO_DISPARITY, alpha, image_size);
  Rectification out;
  out.R1 = cv::Matx33d(r1);
  out.R2 = cv::Matx33d(r2);
  out.P1 = cv::Matx34d(p1);
  out.P2 = cv::Matx34d(p2);
  // OpenCV's Q has -1/Tx = 1/B in (3, 2) for Tx = -B, matching ours.
  out.Q = cv::Matx44d(q);
  return out;
}

Rig make_rig(const StereoCalibrationResult& c, const Rectification& r) {
  Rig rig;
  rig.image_size = c.image_size;
  rig.K1 = c.K1;
  rig.K2 = c.K2;
  rig.D1 = c.D1.clone();
  rig.D2 = c.D2.clone();
  rig.R = c.R;
  rig.T = c.T;
  rig.R1 = r.R1;
  rig.R2 = r.R2;
  rig.P1 = r.P1;
  rig.P2 = r.P2;
  rig.Q = r.Q;
  rig.rms = c.rms_px;
  return rig;
}

Rig make_rig(const StereoCalibrationResult& c, RectificationMethod method) {
  const Rectification r = method == RectificationMethod::kFusiello
                              ? rectify_fusiello(c.K1, c.K2, c.R, c.T, c.image_size)
                              : rectify_opencv(c.K1, c.D1, c.K2, c.D2, c.R, c.T, c.image_size);
  return make_rig(c, r);
}

EpipolarError epipolar_error(const Rig& rig, const std::vector<StereoView>& views) {
  EpipolarError e;
  double sum2 = 0, sum = 0;
  for (const auto& v : views) {
    std::vector<cv::Point2f> l, r;
    cv::undistortPoints(v.left, l, cv::Mat(rig.K1), rig.D1, cv::Mat(rig.R1), cv::Mat(rig.P1));
    cv::undistortPoints(v.right, r, cv::Mat(rig.K2), rig.D2, cv::Mat(rig.R2), cv::Mat(rig.P2));
    for (size_t i = 0; i < l.size(); ++i) {
      const double dv = static_cast<double>(l[i].y) - static_cast<double>(r[i].y);
      sum2 += dv * dv;
      sum += dv;
      e.max_px = std::max(e.max_px, std::abs(dv));
      ++e.points;
    }
  }
  if (e.points > 0) {
    e.rms_px = std::sqrt(sum2 / e.points);
    e.mean_px = sum / e.points;
  }
  return e;
}

RectifiedCoverage rectified_coverage(const Rig& rig) {
  auto fraction = [&](const cv::Matx33d& k, const cv::Mat& d, const cv::Matx33d& r,
                      const cv::Matx34d& p) {
    cv::Mat map_x, map_y;
    cv::initUndistortRectifyMap(cv::Mat(k), d, cv::Mat(r), cv::Mat(p), rig.image_size, CV_32FC1,
                                map_x, map_y);
    const float w = static_cast<float>(rig.image_size.width - 1);
    const float h = static_cast<float>(rig.image_size.height - 1);
    long inside = 0;
    for (int y = 0; y < map_x.rows; ++y)
      for (int x = 0; x < map_x.cols; ++x) {
        const float u = map_x.at<float>(y, x), v = map_y.at<float>(y, x);
        inside += u >= 0 && v >= 0 && u <= w && v <= h;
      }
    return static_cast<double>(inside) / static_cast<double>(map_x.total());
  };
  return {fraction(rig.K1, rig.D1, rig.R1, rig.P1), fraction(rig.K2, rig.D2, rig.R2, rig.P2)};
}

}  // namespace headloc
