#include "headloc/calib/marker.h"

#include <cmath>
#include <map>

#include <opencv2/aruco.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/format.h"

namespace headloc {

namespace {

cv::Ptr<cv::aruco::Dictionary> dictionary_of(const std::string& name) {
  return cv::aruco::getPredefinedDictionary(aruco_dictionary_id(name));
}

std::string id_list(const std::vector<int>& ids) {
  if (ids.empty()) return "none";
  std::string s;
  for (int id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

// The intersection of the quadrilateral's diagonals (0-2 and 1-3).
cv::Point2d diagonal_centre(const std::array<cv::Point2f, 4>& q) {
  const cv::Point2d a(q[0]), b(q[2]), c(q[1]), d(q[3]);
  const cv::Point2d r = b - a, s = d - c;
  const double den = r.x * s.y - r.y * s.x;
  if (std::abs(den) < 1e-9) return (a + b + c + d) * 0.25;
  const double t = ((c.x - a.x) * s.y - (c.y - a.y) * s.x) / den;
  return a + t * r;
}

bool find_marker(const cv::Mat& image, const cv::Ptr<cv::aruco::Dictionary>& dict, int id,
                 std::array<cv::Point2f, 4>& corners, std::vector<int>& seen) {
  cv::Mat grey;
  if (image.channels() == 3)
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else
    grey = image;
  std::vector<std::vector<cv::Point2f>> found;
  std::vector<int> ids;
  const cv::Ptr<cv::aruco::DetectorParameters> params = cv::aruco::DetectorParameters::create();
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
  cv::aruco::detectMarkers(grey, dict, found, ids, params);
  seen = ids;
  for (size_t i = 0; i < ids.size(); ++i) {
    if (ids[i] != id || found[i].size() != 4) continue;
    for (size_t k = 0; k < 4; ++k) corners[k] = found[i][k];
    return true;
  }
  return false;
}

// The disparity of a planar patch, d(u, v) = a u + b v + c over the marker's quadrilateral in the
// left view, by Gauss-Newton on the photometric error sum (L(u, v) - R(u - d(u, v), v))^2 (a plane
// seen by a rectified pair maps left to right by exactly such a shift). Starts from the corners'
// mean disparity; false when it does not converge to a sane plane.
bool align_plane_disparity(const cv::Mat& left_grey, const cv::Mat& right_grey,
                           const std::array<cv::Point2f, 4>& quad, double d0, cv::Vec3d& abc) {
  cv::Mat mask = cv::Mat::zeros(left_grey.size(), CV_8UC1);
  std::vector<cv::Point> poly;
  poly.reserve(quad.size());
  for (const cv::Point2f& p : quad) poly.emplace_back(cvRound(p.x), cvRound(p.y));
  cv::fillConvexPoly(mask, poly, cv::Scalar(255));
  std::vector<cv::Point> pixels;
  cv::findNonZero(mask, pixels);
  if (pixels.size() < 30) return false;
  cv::Mat right_f, grad_x;
  right_grey.convertTo(right_f, CV_32F);
  cv::Sobel(right_f, grad_x, CV_32F, 1, 0, 3, 1.0 / 8.0);
  // Coordinates centred on the quad for a well-conditioned system.
  cv::Point2d m(0, 0);
  for (const cv::Point2f& p : quad) m += cv::Point2d(p) * 0.25;
  abc = {0, 0, d0};
  for (int it = 0; it < 20; ++it) {
    cv::Matx33d jtj = cv::Matx33d::zeros();
    cv::Vec3d jte(0, 0, 0);
    for (const cv::Point& q : pixels) {
      const double du = q.x - m.x, dv = q.y - m.y;
      const double d = abc[0] * du + abc[1] * dv + abc[2];
      const double x = q.x - d;
      if (x < 1 || x > right_f.cols - 2) continue;
      const int x0 = static_cast<int>(std::floor(x));
      const double fx = x - x0;
      const float* r = right_f.ptr<float>(q.y);
      const float* g = grad_x.ptr<float>(q.y);
      const double rv = (1 - fx) * static_cast<double>(r[x0]) + fx * static_cast<double>(r[x0 + 1]);
      const double gv = (1 - fx) * static_cast<double>(g[x0]) + fx * static_cast<double>(g[x0 + 1]);
      const double e = left_grey.at<std::uint8_t>(q) - rv;
      // de/dd = +gv (R is sampled at u - d).
      const cv::Vec3d j(gv * du, gv * dv, gv);
      jtj += j * j.t();
      jte += j * e;
    }
    cv::Vec3d step;
    if (!cv::solve(jtj, -jte, step, cv::DECOMP_CHOLESKY)) return false;
    abc += step;
    if (std::abs(abc[2] - d0) > 4) return false;
    if (cv::norm(step) < 1e-4) break;
  }
  // Back to image coordinates: d = a u + b v + (c - a m.x - b m.y).
  abc[2] -= abc[0] * m.x + abc[1] * m.y;
  return true;
}

cv::Mat to_grey(const cv::Mat& image) {
  cv::Mat grey;
  if (image.channels() == 3)
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  else
    grey = image;
  return grey;
}

}  // namespace

int aruco_dictionary_id(const std::string& name) {
  static const std::map<std::string, int> names = {
      {"4x4_50", cv::aruco::DICT_4X4_50},          {"4x4_100", cv::aruco::DICT_4X4_100},
      {"4x4_250", cv::aruco::DICT_4X4_250},        {"4x4_1000", cv::aruco::DICT_4X4_1000},
      {"5x5_50", cv::aruco::DICT_5X5_50},          {"5x5_100", cv::aruco::DICT_5X5_100},
      {"5x5_250", cv::aruco::DICT_5X5_250},        {"5x5_1000", cv::aruco::DICT_5X5_1000},
      {"6x6_50", cv::aruco::DICT_6X6_50},          {"6x6_100", cv::aruco::DICT_6X6_100},
      {"6x6_250", cv::aruco::DICT_6X6_250},        {"6x6_1000", cv::aruco::DICT_6X6_1000},
      {"7x7_50", cv::aruco::DICT_7X7_50},          {"7x7_100", cv::aruco::DICT_7X7_100},
      {"7x7_250", cv::aruco::DICT_7X7_250},        {"7x7_1000", cv::aruco::DICT_7X7_1000},
      {"original", cv::aruco::DICT_ARUCO_ORIGINAL}};
  const auto it = names.find(name);
  if (it == names.end())
    throw OptionError("marker dictionary = '" + name +
                      "': expected 4x4_50, 4x4_100, 4x4_250, 4x4_1000, 5x5_*, 6x6_*, 7x7_* (same "
                      "sizes) or original");
  return it->second;
}

cv::Mat draw_marker_picture(const std::string& dictionary, int id, int side_px, int margin_px) {
  const cv::Ptr<cv::aruco::Dictionary> dict = dictionary_of(dictionary);
  require_option(
      id >= 0 && id < dict->bytesList.rows, "marker id", std::to_string(id),
      "0.." + std::to_string(dict->bytesList.rows - 1) + " for dictionary " + dictionary);
  require_option(side_px >= 16, "marker side_px", std::to_string(side_px), ">= 16 pixels");
  require_option(margin_px >= 0, "marker margin_px", std::to_string(margin_px), ">= 0 pixels");
  cv::Mat marker;
  cv::aruco::drawMarker(dict, id, side_px, marker, 1);
  cv::Mat grey(side_px + 2 * margin_px, side_px + 2 * margin_px, CV_8UC1, cv::Scalar(255));
  marker.copyTo(grey(cv::Rect(margin_px, margin_px, side_px, side_px)));
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

void MarkerOptions::validate() const {
  aruco_dictionary_id(dictionary);
  require_option(side_m >= 0, "marker side_m", fixed(side_m, 4), ">= 0 metres (0: unchecked)");
  require_option(max_side_error > 0 && max_side_error < 1, "max_side_error",
                 fixed(max_side_error, 3), "(0, 1)");
  require_option(max_row_error_px > 0, "max_row_error_px", fixed(max_row_error_px, 3), "> 0");
}

MarkerLocation locate_marker(const Rig& rig, const cv::Mat& left_rect, const cv::Mat& right_rect,
                             int id, const MarkerOptions& options) {
  options.validate();
  require_image_size(rig, left_rect.size(), "the left image");
  require_image_size(rig, right_rect.size(), "the right image");
  const cv::Ptr<cv::aruco::Dictionary> dict = dictionary_of(options.dictionary);
  MarkerLocation m;
  m.found_left = find_marker(left_rect, dict, id, m.corners_left, m.ids_left);
  m.found_right = find_marker(right_rect, dict, id, m.corners_right, m.ids_right);
  if (!m.found_left || !m.found_right) {
    m.refused = "marker " + std::to_string(id) + " (" + options.dictionary + ") not found in the " +
                (!m.found_left && !m.found_right ? "left and right views"
                 : !m.found_left                 ? "left view"
                                                 : "right view") +
                " (markers seen: left " + id_list(m.ids_left) + "; right " + id_list(m.ids_right) +
                ")";
    return m;
  }
  double sum2 = 0;
  for (size_t k = 0; k < 4; ++k) {
    sum2 += std::pow(m.corners_left[k].y - m.corners_right[k].y, 2);
    m.corners_3d[k] = triangulate_rectified(rig, m.corners_left[k], m.corners_right[k]);
    if (!std::isfinite(m.corners_3d[k][2])) {
      m.refused = "marker corner " + std::to_string(k) + " has no positive disparity";
      return m;
    }
  }
  m.row_error_rms_px = std::sqrt(sum2 / 4);
  if (m.row_error_rms_px > options.max_row_error_px) {
    m.refused = "the marker's corners are " + fixed(m.row_error_rms_px, 2) +
                " px RMS apart in height between the rectified views (at most " +
                fixed(options.max_row_error_px, 2) + "): the rig does not match these cameras";
    return m;
  }
  // The centre's disparity from the whole marker (the corners alone are a few tenths of a pixel
  // off in each view: 0.3 px of disparity is 8 cm at 4 m with a 0.12 m baseline).
  const cv::Point2d c = diagonal_centre(m.corners_left);
  double d0 = 0;
  for (size_t k = 0; k < 4; ++k)
    d0 += static_cast<double>(m.corners_left[k].x - m.corners_right[k].x) / 4.0;
  cv::Vec3d abc;
  if (!align_plane_disparity(to_grey(left_rect), to_grey(right_rect), m.corners_left, d0, abc)) {
    m.refused = "the marker's views could not be aligned (too small, blurred or occluded in one)";
    return m;
  }
  const double d = abc[0] * c.x + abc[1] * c.y + abc[2];
  m.center_left = triangulate_rectified(rig, c, {c.x - d, c.y});
  for (size_t k = 0; k < 4; ++k) {  // the corners from the same plane
    const cv::Point2d q(m.corners_left[k]);
    m.corners_3d[k] =
        triangulate_rectified(rig, q, {q.x - (abc[0] * q.x + abc[1] * q.y + abc[2]), q.y});
  }
  m.side_m = 0;
  for (size_t k = 0; k < 4; ++k)
    m.side_m += cv::norm(m.corners_3d[k] - m.corners_3d[(k + 1) % 4]) / 4;
  if (!std::isfinite(m.center_left[2])) {
    m.refused = "the marker's centre has no positive disparity";
    return m;
  }
  if (options.side_m > 0 && std::abs(m.side_m / options.side_m - 1) > options.max_side_error) {
    m.refused = "the marker measures " + fixed(m.side_m * 1000, 1) + " mm a side in 3D, " +
                fixed(options.side_m * 1000, 1) +
                " mm expected: a wrong marker size, or a rig whose baseline is off";
    return m;
  }
  m.ok = true;
  return m;
}

}  // namespace headloc
