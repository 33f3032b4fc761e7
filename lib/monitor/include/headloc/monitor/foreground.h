// Presence without a face: a learned background depth of the empty cell, and the foreground
// volume standing on the floor in front of it (the fixed-camera version of the occupancy-grid
// background of kinect-depth-skin-face-detection.txt, III: sampling points, mapped to floor cells,
// background cells excluded).
//
// Background: on a grid of sampling points (every stride-th pixel of every stride-th row of the
// left rectified image), the median disparity over the learning frames where it was valid; +inf
// where fewer than min_valid_share of the frames had a disparity.
//
// Foreground: a sampling point whose disparity is valid and exceeds the background by margin_px
// (nearer), or whose background is unknown, is reprojected with Q to p_left; it counts if it stands
// min_height_m..max_height_m above the floor. Points are binned into floor cells of cell_m; a cell
// with min_points_per_cell points is occupied with the height of its highest point. 8-connected
// occupied cells form a blob; its volume is sum(cell_m^2 * height). A blob of at least
// min_volume_m3 is a person-sized intrusion (a standing adult's column is ~0.15-0.4 m^3).
//
// A blob's distance to the hazard is that of its nearest_rank-th nearest point (floor distance;
// by default 1, its nearest). A rank above 1 is less biased: the nearest of a few hundred noisy
// disparities is biased towards the hazard, and one stray point does not decide alone, while a
// real near part of at least nearest_rank sampling points (a hand, an arm) still does. It is not
// the default because the rank's gain was small and it used up the room person_margin_m leaves
// over the laxer errors (docs/monitor.md, "Sequences": "A less biased nearest point").
#pragma once

#include <filesystem>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

struct PresenceOptions {
  int stride = 4;                // sampling step, pixels, [1, 32]
  int learn_frames = 30;         // frames --learn-background averages, [1, 10000]
  double min_valid_share = 0.5;  // share of learning frames with a disparity for a known
                                 // background, (0, 1]
  double margin_px = 1.5;        // disparity above the background that counts as nearer, px, > 0
  double min_height_m = 0.25;    // lowest foreground point above the floor, metres, >= 0
  double max_height_m = 2.4;     // highest, metres, > min_height_m
  double cell_m = 0.10;          // floor cell side, metres, (0, 1]
  int min_points_per_cell = 6;   // points that make a cell occupied, >= 1 (a person 4 m away
                                 // gives ~35 per cell at 320x240 with stride 4)
  double min_volume_m3 = 0.06;   // blob volume that means a person; 0 disables presence, m^3
  int nearest_rank = 1;          // a blob's distance is that of its nearest_rank-th nearest
                                 // point, [1, 64]; 1 = the nearest point (a blob of fewer
                                 // points: its nearest). 3 measured: docs/monitor.md
  // Learn the background from, and find the foreground on, measured disparities only
  // (PerceptionResult::disparity_valid; the interpolated ones are treated as unknown). Off by
  // default: the synthetic sequences' safety figures are measured without it. On a real outdoor
  // camera the interpolation across textureless and overexposed ground makes person-sized
  // foreground in empty frames (docs/monitor.md, "A real camera: the OAK-D recording").
  bool measured_only = false;
  void validate() const;
};

// What presence reads of a frame, as a whole map: disparity itself, or with measured_only a copy
// with +inf wherever valid is 0 (valid: CV_8U of its size, else Error; empty: the disparity as it
// is). The plain reference: BackgroundLearner::add and find_foreground take the mask and apply it
// at their sampling points only, with the same result (tests/monitor/foreground_test.cc).
cv::Mat presence_disparity(const cv::Mat& disparity, const cv::Mat& valid,
                           const PresenceOptions& options);

struct BackgroundModel {
  cv::Size image_size;  // the left rectified image size it was learned on
  int stride = 4;       // sampling step, pixels
  int frames = 0;       // frames learned from
  cv::Mat disparity;    // CV_32F, ceil(h/stride) x ceil(w/stride), px; +inf = unknown
};

// Accumulates disparity maps of the empty cell.
class BackgroundLearner {
 public:
  explicit BackgroundLearner(PresenceOptions options = {});
  // disparity: CV_32F left rectified, +inf (or NaN) invalid. All maps must share one size. valid
  // (with options.measured_only; empty: none): CV_8U, 0 where the disparity was interpolated,
  // read as invalid (as presence_disparity makes it).
  void add(const cv::Mat& disparity, const cv::Mat& valid = {});
  int frames() const { return static_cast<int>(samples_.size()); }
  bool done() const { return frames() >= options_.learn_frames; }
  // Median per sampling point. Throws Error if no frame was added.
  BackgroundModel finish() const;

 private:
  PresenceOptions options_;
  std::vector<cv::Mat> samples_;  // sampled maps
  cv::Size size_;
};

// OpenCV FileStorage YAML (machine-written): image_width, image_height, stride, frames, disparity.
// The write is atomic; read throws FileError naming the key.
void write_background(const BackgroundModel& model, const std::filesystem::path& path);
BackgroundModel read_background(const std::filesystem::path& path);

// A foreground point and its floor distance from the hazard.
struct FloorPoint {
  cv::Vec3d p_left{0, 0, 0};  // metres, left rectified frame
  double distance_m = 0;      // floor distance from the hazard, metres
};

// The rank-th nearest of a set of points, kept as they come: the rank points of least distance_m
// seen so far (ties: the first seen), so a blob's is the merge of its cells'. Costs O(rank) per
// point; rank >= 1 (checked: Error).
class RankedNearest {
 public:
  explicit RankedNearest(int rank);
  void add(const FloorPoint& p);
  void merge(const RankedNearest& other);
  // The rank-th nearest point; the nearest when fewer than rank were added (the stricter
  // answer); nullopt when none was.
  std::optional<FloorPoint> ranked() const;
  int count() const { return count_; }  // points added (merged ones included)

 private:
  int rank_;
  int count_ = 0;
  std::vector<FloorPoint> kept_;  // ascending distance_m, at most rank_
};

// Reference for RankedNearest: sorts every point (stable, so ties keep the first) and takes the
// rank-th, or the nearest when there are fewer.
std::optional<FloorPoint> ranked_nearest_reference(std::vector<FloorPoint> points, int rank);

struct ForegroundBlob {
  cv::Vec3d centroid_left;        // mean of its points, metres, left rectified frame
  cv::Vec3d nearest_left;         // its nearest_rank-th point nearest the hazard on the floor
  double nearest_distance_m = 0;  // floor distance from the hazard to nearest_left
  double closest_distance_m = 0;  // its single nearest point's (<= nearest_distance_m)
  double volume_m3 = 0;
  double max_height_m = 0;  // above the floor
  double min_height_m = 0;  // its lowest point above the floor (>= options.min_height_m)
  int cells = 0;
  // Its occupied cells: the floor projection of each cell's mean point, metres, left rectified
  // frame (for box zones and the live view; a cell is a square of cell_m around it).
  std::vector<cv::Vec3d> footprint_left;
  int points = 0;
};

struct ForegroundResult {
  std::vector<ForegroundBlob> blobs;  // largest first
  int foreground_points = 0;
  double total_volume_m3 = 0;
  double time_ms = 0;
};

// Finds the foreground of one disparity map against the background. disparity must have the
// background's image size (checked: Error); valid as for BackgroundLearner::add. Q is the rig's
// disparity-to-depth matrix, floor the plane (n.x + d = 0, n up), hazard_left the point distances
// are measured from.
ForegroundResult find_foreground(const cv::Mat& disparity, const BackgroundModel& background,
                                 const cv::Matx44d& Q, const cv::Vec4d& floor,
                                 const cv::Vec3d& hazard_left, const PresenceOptions& options,
                                 const cv::Mat& valid = {});

// Share of finite disparities on the sampling grid (for the coverage fault).
double disparity_coverage(const cv::Mat& disparity, int stride);

}  // namespace headloc
