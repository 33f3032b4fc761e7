// Scoring disparity maps against ground truth (Middlebury conventions), and the OpenCV peers that
// every evaluation runs beside headloc.
#pragma once

#include <filesystem>
#include <iosfwd>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

// Loads ground truth as CV_32FC1 disparity in pixels, +inf where unknown:
//  - 8- or 16-bit PNG/PGM: disparity = value / scale, 0 = unknown;
//  - PFM: as stored (scale ignored), +inf (or NaN) = unknown.
// Throws FileError on an unreadable file.
cv::Mat load_ground_truth(const std::filesystem::path& path, double scale);

struct DisparityScore {
  double bad1 = 0;            // share of known-GT pixels with |d - gt| > 1 px or no disparity, 0..1
  double bad2 = 0;            // the same at 2 px
  double coverage = 0;        // share of known-GT pixels with a disparity, 0..1
  double bad1_measured = 0;   // share of bad-1px among the covered pixels only
  double mean_abs_error = 0;  // over covered pixels, px
  size_t known = 0;           // pixels with known ground truth
};

// Scores estimate (CV_32FC1, +inf invalid) against gt over gt's known pixels; invalid output
// counts as bad.
DisparityScore score_disparity(const cv::Mat& estimate, const cv::Mat& gt);

std::ostream& operator<<(std::ostream& os, const DisparityScore& s);

// One scene of a Middlebury-style folder described by scenes.csv (see data/middlebury/SOURCE.txt).
struct StereoScene {
  std::string name;
  std::filesystem::path left, right, gt;
  double gt_scale = 1;     // ground-truth divisor
  int max_disparity = 64;  // search range: a multiple of 16 above the largest true disparity
};

// Parses scenes.csv in dir (columns scene, left, right, gt_left, gt_divisor, max_gt_disp_px).
// Throws FileError naming the file and the line on malformed rows or missing files.
std::vector<StereoScene> read_scene_list(const std::filesystem::path& dir);

// OpenCV peers, configured as an informed user would: StereoBM with the given block, left-right
// check (disp12MaxDiff 1) and speckle filter on; StereoSGBM (block 5, P1 = 8 B^2, P2 = 32 B^2,
// LR check and speckle filter on). Both return CV_32FC1 disparity, +inf where OpenCV marks invalid.
cv::Mat opencv_bm_disparity(const cv::Mat& left_gray, const cv::Mat& right_gray, int max_disparity,
                            int block);
cv::Mat opencv_sgbm_disparity(const cv::Mat& left_gray, const cv::Mat& right_gray,
                              int max_disparity);

// Converts OpenCV's fixed-point CV_16S disparity (x16) to float pixels, +inf where negative.
cv::Mat from_opencv_fixed_point(const cv::Mat& disparity_x16);

}  // namespace headloc
