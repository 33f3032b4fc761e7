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

// Scores estimate only where mask (CV_8UC1) is non-zero: elsewhere it counts as no disparity.
DisparityScore score_disparity(const cv::Mat& estimate, const cv::Mat& mask, const cv::Mat& gt);

// One point of a sparsification curve.
struct SparsificationPoint {
  double coverage = 0;  // share of known-GT pixels taken, 0..1
  double bad1 = 0;      // bad-1px share among them, 0..1; NaN where none (or too few) were measured
  float threshold = 0;  // the lowest confidence taken: a threshold that gives this coverage
};

// The known-GT pixels with a finite estimate, ranked by confidence (CV_32FC1, higher first; ties in
// raster order): the sparsification curve (bad-1px of the most confident k% of the known-GT
// pixels) and the mask a confidence threshold gives.
class ConfidenceRanking {
 public:
  ConfidenceRanking(const cv::Mat& estimate, const cv::Mat& confidence, const cv::Mat& gt);
  // The most confident pixels making up share k of the known-GT pixels (NaN bad1 past the
  // measured share).
  SparsificationPoint at_coverage(double k) const;
  // Every ranked pixel with confidence >= threshold.
  SparsificationPoint at_threshold(float threshold) const;
  double measured_share() const;  // ranked / known

 private:
  SparsificationPoint take(size_t n) const;
  std::vector<float> confidence_;   // descending
  std::vector<size_t> bad_before_;  // bad_before_[n]: bad pixels among the first n
  size_t known_ = 0;
};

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
// LR check and speckle filter on, uniqueness ratio in percent, 10 by default). Both return CV_32FC1
// disparity, +inf where OpenCV marks invalid.
cv::Mat opencv_bm_disparity(const cv::Mat& left_gray, const cv::Mat& right_gray, int max_disparity,
                            int block);
cv::Mat opencv_sgbm_disparity(const cv::Mat& left_gray, const cv::Mat& right_gray,
                              int max_disparity, int uniqueness_ratio = 10);

// Converts OpenCV's fixed-point CV_16S disparity (x16) to float pixels, +inf where negative.
cv::Mat from_opencv_fixed_point(const cv::Mat& disparity_x16);

}  // namespace headloc
