// Head pose features from the measured disparity of a head window (depth-verified-tracking-head-
// pose.txt, section III.B), optionally with gradient histograms of the left image.
//
// The window: a square of side s = window_m * f / Z_c pixels centred on the projection
// (f x / z + cx, f y / z + cy) of the head centre c = (x, y, z) in the left rectified frame, Z_c =
// z. It covers the same metric area at every distance, so the features need no scale search.
//
// Face normalisation (the seed "normalises the depth of the face"): each measured pixel's depth
// Z = f B / d is taken relative to the face's reference depth Z_ref (the median of the measured
// depths in the middle half of the window that lie within 0.3 m of z), in units of depth_range_m,
// and clipped:  n = clamp((Z - Z_ref) / depth_range_m, -1, 1). The background behind the head is
// thus +1 and anything in front of the face (a hand) -1, at any distance.
//
// Depth features (the seed's "average depths of the regions on the rows and columns, borders
// left out"): the window is cut into grid x grid cells; the cells of the outer `border` rings are
// left out; each remaining cell gives the mean n of its measured pixels (a cell without one: +1,
// like background). (grid - 2 border)^2 values, row-major.
//
// Intensity features (beyond the seed, when `intensity` is on): the grey left window resampled
// to hog_size x hog_size pixels and described by cv::HOGDescriptor (cells hog_size/hog_cells,
// blocks of 2 x 2 cells, stride one cell, 9 unsigned orientation bins): 9 * 4 * (hog_cells - 1)^2
// values (36 with 2 cells, 324 with 4, 1764 with 8), or with `pixels` the window's pixels. With
// hog_mask the background (measured depth behind the face) is painted flat grey first.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

struct PoseFeatureOptions {
  int grid = 12;                // cells per side of the window; 4..32
  int border = 1;               // rings of cells left out at each side; 0..(grid - 2) / 2
  double window_m = 0.26;       // side of the window at the head's depth, metres; 0.1..0.6
  double depth_range_m = 0.12;  // normalisation of the relative depth, metres; 0.02..0.5
  bool intensity = false;       // append the left image's gradient histograms (HOG)
  int hog_size = 32;            // side of the resampled grey window, pixels; 16, 32 or 64
  int hog_cells = 4;            // HOG cells per side of it (2, 4 or 8; hog_size / hog_cells >= 4)
  // Before the HOG, grey pixels measured well behind the face (depth > Z_ref + depth_range_m,
  // the background; the mask cleaned by a 5 x 5 median and grown by 2 pixels) are replaced by
  // the mean grey of the others, so that the wall's texture
  // does not fill the gradient histograms; unmeasured pixels are kept.
  bool hog_mask = false;
  // Mirror symmetry (with intensity): the grey window resampled to hog_size is compared with its
  // left-right mirror about kPoseSymmetryAxes vertical axes around its middle (every pixel
  // column from hog_size / 8 to 7 hog_size / 8 of the middle rows, up to hog_size / 4 columns
  // either side): the mean absolute difference at each axis, standardised over the axes (mean 0,
  // sd 1), so that only where the face agrees best with its mirror (its axis: the nose line, which
  // moves with the yaw) is kept, not its contrast. Appended after the HOG.
  bool symmetry = false;
  // Instead of the HOG (with intensity): the resampled grey window's own pixels, standardised per
  // window (mean 0, sd 1; a flat window all 0), hog_size^2 values in rows: the input of a learned
  // descriptor (bench/pose/pose_cnn). hog_cells and hog_mask do not apply; not with symmetry.
  bool pixels = false;
  // Throws OptionError naming the field and the value.
  void validate() const;
  bool operator==(const PoseFeatureOptions&) const = default;
};

int pose_depth_feature_count(const PoseFeatureOptions& options);
// The HOG and, with symmetry, the mirror scores: 0 when intensity is off.
int pose_intensity_feature_count(const PoseFeatureOptions& options);
int pose_symmetry_feature_count(const PoseFeatureOptions& options);  // the last of them
int pose_feature_count(const PoseFeatureOptions& options);

// The rectified left camera: focal length f and principal point (pixels), baseline B (metres).
struct PoseCamera {
  double focal_px = 480.0;
  cv::Point2d principal_px{320.0, 240.0};
  double baseline_m = 0.12;
  static PoseCamera from_rig(const Rig& rig);
};

struct PoseFeatures {
  cv::Mat values;   // 1 x pose_feature_count CV_32F: depth cells, then intensity (HOG, symmetry)
  cv::Rect window;  // the head window, left rectified pixels (may reach outside)
  double reference_depth_m;  // Z_ref
  double measured_share;     // share of the window's inner cells' pixels that were measured, 0..1
};

// disparity: CV_32FC1 (+inf invalid); measured: CV_8UC1, 255 where the disparity was measured
// (not interpolated), or empty to take every finite disparity; left: 8-bit BGR or grey of the
// same size (needed only with intensity). center_left: the head centre, metres, z > 0.
// Returns nullopt (an expected outcome) when the window lies outside the image or fewer than
// 10 measured pixels near the head's depth give no reference depth. Throws Error for images of
// the wrong type or size.
// depth_cells false (for a model that gives the depth cells no weight, e.g. the estimator's first
// look before the window alignment): the depth cells are left 0 and measured_share is 0.
// kernels: the fast grey window and area resize of pose_kernels.h (the default) or their OpenCV
// references; the features are the same to the bit (tests/pose/pose_kernels_test.cc).
enum class PoseKernels { kFast, kReference };
std::optional<PoseFeatures> extract_pose_features(const cv::Mat& disparity, const cv::Mat& measured,
                                                  const cv::Mat& left, const PoseCamera& camera,
                                                  const cv::Vec3d& center_left,
                                                  const PoseFeatureOptions& options,
                                                  bool depth_cells = true,
                                                  PoseKernels kernels = PoseKernels::kFast);

}  // namespace headloc
