// Model-based head pose: rigid registration of the measured head points (the stereo 3D points of
// the head window's measured disparities) against a mean head surface, by Gauss-Newton on a
// robust (Tukey) point-to-surface distance read from a precomputed signed distance field.
//
// Head frame (as the renderer's meshes, lib/testing/head_mesh.h): metres, x the person's right,
// y forward (out of the face), z up, origin the head centre. A pose (yaw, pitch, roll, DESIGN.md
// and pose_estimator.h) with a head centre c (left rectified frame: x right, y down, z forward)
// places a head point v at  p = c + s F(c) Rz(yaw) Rx(pitch) Ry(roll) v,  F(c) the reference
// frame whose columns are (in camera coordinates) the lateral axis x_F = y_F x z_F, the forward
// axis y_F = -c / |c| (from the head to the camera) and the up axis z_F (camera up, -y,
// orthogonalised against y_F); s the head's scale relative to the mean head.
#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/pose/pose_features.h"

namespace headloc {

// F(c) R(yaw, pitch, roll): the head-to-camera rotation of a head at centre c (metres, z > 0).
cv::Matx33d pose_rotation_in_camera(const cv::Vec3d& center_left, const cv::Vec3d& angles_deg);
// The inverse: yaw, pitch, roll (degrees; pitch in -90..90) of a head-to-camera rotation.
cv::Vec3d pose_angles_from_rotation(const cv::Vec3d& center_left, const cv::Matx33d& rotation);

// The mean head as oriented surface points (head frame, metres) with their outward unit normals.
struct HeadSurface {
  std::vector<cv::Vec3f> points, normals;
};
// Vertices and triangles (counter-clockwise seen from outside) to a surface: each vertex with
// its area-weighted normal, every `stride`-th vertex kept (>= 1). Throws Error on bad indices.
HeadSurface head_surface_from_mesh(const std::vector<cv::Vec3f>& vertices,
                                   const std::vector<cv::Vec3i>& triangles, int stride = 1);

// Signed distance to the surface (positive outside) on a regular grid around it: each cell's
// value is the distance to the tangent plane of its nearest surface point (exact for cells near
// a smooth surface), clamped to +-band_m, where no surface point lies within band_m. Read back
// by trilinear interpolation; the gradient is that of the interpolant.
class HeadDistanceField {
 public:
  HeadDistanceField() = default;
  // voxel_m 0.001..0.02, band_m voxel_m..0.1. Throws Error for an empty surface.
  HeadDistanceField(const HeadSurface& surface, double voxel_m, double band_m);
  bool empty() const { return values_.empty(); }
  double band_m() const { return band_m_; }
  // Signed distance at q (head frame, metres) and, when gradient is given, its gradient; outside
  // the grid +band_m with gradient 0.
  double distance(const cv::Vec3d& q, cv::Vec3d* gradient = nullptr) const;

 private:
  double voxel_ = 0.005, band_m_ = 0.03;
  cv::Vec3d origin_{0, 0, 0};
  int nx_ = 0, ny_ = 0, nz_ = 0;
  std::vector<float> values_;
};
// The plain reference: the same signed distance (tangent plane of the nearest surface point,
// clamped to +-band_m) by a search over every surface point, without the grid.
double head_surface_distance_reference(const HeadSurface& surface, const cv::Vec3d& q,
                                       double band_m);

struct PoseRegistrationOptions {
  double window_m = 0.26;        // the head window's side at the head's depth (as the features)
  double max_depth_gap_m = 0.2;  // points farther than this in depth from the centre are left out
  int max_points = 300;          // the measured pixels are subsampled on a grid to at most this
  int min_points = 30;           // fewer: no registration
  int iterations = 12;           // Gauss-Newton steps per start
  double tukey_m = 0.015;        // Tukey's c at 1 m; grows with the depth noise (Z^2)
  // The first half of the iterations use this c instead (a wider basin); 0: tukey_m throughout.
  double coarse_tukey_m = 0.0;
  double scale = 0.23 / 0.235;  // the head's size relative to the mean head surface
  // Starts besides the given pose: the given yaw +- each of these (degrees).
  std::vector<double> yaw_starts_deg{};
  // With a surface given to register_head_pose: the starts are compared by their cost plus this
  // weight times the model-to-data cost (the mean Tukey loss of the measured minus the model's
  // depth at the surface points that face the camera); 0: the data-to-model cost alone.
  double model_cost_weight = 0.0;
  // Weak prior towards the start's rotation (per radian squared, relative to the point term's
  // weight); 0: none.
  double rotation_prior = 0.0;
  void validate() const;
};

struct PoseRegistration {
  cv::Vec3d angles_deg{0, 0, 0};
  cv::Vec3d center_left{0, 0, 0};
  double cost = 0.0;  // mean Tukey loss per point, at the end (m^2 units, / c^2)
  int points = 0, inliers = 0;
};

// Registers the measured points of the window around center_left (disparity CV_32FC1 with +inf
// or non-positive where not measured; measured CV_8UC1 255 where measured, or empty) starting
// at (center_left, start_deg). nullopt when too few points are measured. surface (optional):
// the model-to-data check of the starts (PoseRegistrationOptions::model_cost_weight).
std::optional<PoseRegistration> register_head_pose(
    const cv::Mat& disparity, const cv::Mat& measured, const PoseCamera& camera,
    const cv::Vec3d& center_left, const cv::Vec3d& start_deg, const HeadDistanceField& field,
    const PoseRegistrationOptions& options, const HeadSurface* surface = nullptr);

}  // namespace headloc
