#include "headloc/calib/outputs.h"

#include <cassert>
#include <iomanip>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

void matrix(std::ostringstream& os, const char* key, int rows, int cols, const double* data) {
  os << key << ":\n  rows: " << rows << "\n  cols: " << cols << "\n  data: [";
  for (int i = 0; i < rows * cols; ++i) os << (i ? ", " : "") << data[i];
  os << "]\n";
}

}  // namespace

std::string ros_camera_info_yaml(const Rig& rig, RigSide side, const std::string& camera_name) {
  const bool left = side == RigSide::kLeft;
  const cv::Matx33d& k = left ? rig.K1 : rig.K2;
  cv::Mat d;
  (left ? rig.D1 : rig.D2).convertTo(d, CV_64F);
  d = d.reshape(1, 1).clone();
  const cv::Matx33d& r = left ? rig.R1 : rig.R2;
  const cv::Matx34d& p = left ? rig.P1 : rig.P2;
  std::ostringstream os;
  os << std::setprecision(12);
  os << "image_width: " << rig.image_size.width << "\n";
  os << "image_height: " << rig.image_size.height << "\n";
  os << "camera_name: " << camera_name << "\n";
  matrix(os, "camera_matrix", 3, 3, k.val);
  os << "distortion_model: " << (d.total() > 5 ? "rational_polynomial" : "plumb_bob") << "\n";
  matrix(os, "distortion_coefficients", 1, static_cast<int>(d.total()), d.ptr<double>());
  matrix(os, "rectification_matrix", 3, 3, r.val);
  matrix(os, "projection_matrix", 3, 4, p.val);
  return os.str();
}

void write_ros_camera_info(const Rig& rig, const std::filesystem::path& dir) {
  if (!std::filesystem::is_directory(dir)) throw FileError(dir, "is not a folder");
  write_text_atomic(dir / "left.yaml", ros_camera_info_yaml(rig, RigSide::kLeft, "left"));
  write_text_atomic(dir / "right.yaml", ros_camera_info_yaml(rig, RigSide::kRight, "right"));
}

cv::Mat make_rectified_preview(const Rig& rig, const cv::Mat& left, const cv::Mat& right,
                               const std::vector<cv::Point2f>& left_corners,
                               const std::vector<cv::Point2f>& right_corners, int line_spacing_px) {
  assert(line_spacing_px > 0);
  auto rectify = [&](const cv::Mat& image, const cv::Matx33d& k, const cv::Mat& d,
                     const cv::Matx33d& r, const cv::Matx34d& p,
                     const std::vector<cv::Point2f>& corners) {
    cv::Mat bgr;
    if (image.channels() == 1)
      cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
    else
      bgr = image;
    cv::Mat map1, map2, out;
    cv::initUndistortRectifyMap(cv::Mat(k), d, cv::Mat(r), cv::Mat(p), rig.image_size, CV_32FC1,
                                map1, map2);
    cv::remap(bgr, out, map1, map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    if (!corners.empty()) {
      std::vector<cv::Point2f> rect;
      cv::undistortPoints(corners, rect, cv::Mat(k), d, cv::Mat(r), cv::Mat(p));
      for (const auto& c : rect) cv::circle(out, c, 3, cv::Scalar(0, 0, 255), 1, cv::LINE_AA);
    }
    return out;
  };
  const cv::Mat l = rectify(left, rig.K1, rig.D1, rig.R1, rig.P1, left_corners);
  const cv::Mat r = rectify(right, rig.K2, rig.D2, rig.R2, rig.P2, right_corners);
  cv::Mat both;
  cv::hconcat(l, r, both);
  for (int y = line_spacing_px / 2, i = 0; y < both.rows; y += line_spacing_px, ++i) {
    const cv::Scalar colour = i % 2 ? cv::Scalar(0, 255, 0) : cv::Scalar(255, 255, 0);
    cv::line(both, {0, y}, {both.cols - 1, y}, colour, 1, cv::LINE_8);
  }
  return both;
}

}  // namespace headloc
