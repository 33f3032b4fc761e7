// Triangulation (stereo-color-face-localization.txt eqs. 2-5) and the fast rectified path.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

// Least-squares intersection of N >= 2 viewing rays (eqs. 2-5): P_i are 3x4 projection matrices,
// m_i the pixel observations. Returns the point in the frame the P_i map from. Solves the 2N x 3
// system A x = b by QR (eq. 2's normal equations are ill-conditioned; the minimiser is the same).
// Note: the seed's eq. 4 repeats p_<14> in the v rows; the correct entry is p_<24>.
cv::Vec3d triangulate(const std::vector<cv::Matx34d>& projections,
                      const std::vector<cv::Point2d>& pixels);

// Rectified path: the point in the left rectified frame seen at left pixel (u, v) with disparity
// d > 0: Z = f B / d, X = (u - cx) Z / f, Y = (v - cy) Z / f.
cv::Vec3d point_from_disparity(const Rig& rig, double u, double v, double disparity_px);

// Depth (metres) for a disparity (px); +inf for d <= 0 or invalid.
double depth_from_disparity(const Rig& rig, double disparity_px);
// Disparity (px) for a depth (metres).
double disparity_from_depth(const Rig& rig, double depth_m);

// Points of a whole disparity map, CV_32FC3 in metres in the left rectified frame; NaN where
// the disparity is invalid or <= 0.
cv::Mat points_from_disparity(const Rig& rig, const cv::Mat& disparity);

// Writes a binary little-endian PLY point cloud of the finite points with colours from bgr
// (8-bit BGR of the same size, or empty for grey-white). Atomic. Returns the number of points.
size_t write_ply(const std::filesystem::path& path, const cv::Mat& points, const cv::Mat& bgr);

}  // namespace headloc
