// The stages of HeadLocator::locate (head_locator.h), one function each, exposed so that each is
// tested on its own (tests/head/head_stages_test.cc). locate() is:
//   make_grid_images -> search_slice per slice -> sort -> list_candidates (plain suppression) ->
//   per candidate in score order: suppressed_by_accepted, measure_head, decide_shape, the
//   photometric relief, decide_relief, inside_an_accepted_head -> optional Haar -> one head per
//   person.
// The suppression rule (overlaps_kept) is the one rule both passes use.
#pragma once

#include <array>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/head/head_locator.h"
#include "headloc/head/silhouette.h"

namespace headloc {

// The rectified left camera: focal length, principal point, f * baseline.
struct LocatorCamera {
  double f = 0, cx = 0, cy = 0, fb = 0;
  static LocatorCamera of(const Rig& rig);
};

// One depth slice of the search (step 2) with its reprojected silhouette (step 3) and its
// geometry look-up table (step 8).
struct HeadSlice {
  double z = 0, z_near = 0, z_far = 0;  // centre and range, metres
  float d_lo = 0, d_hi = 0;             // disparity range (d_lo, d_hi], full-resolution px
  int w = 0, h = 0;                     // window, grid pixels
  std::vector<ModelRect> model;         // grid pixels, window-relative
  int model_area = 0;
  int x_min = 0, x_max = 0, y_min = 0, y_max = 0;  // window top-left search range, inclusive
  std::vector<std::uint8_t> admitted;    // geometry LUT over (y - y_min, x - x_min); empty = all
  long long admitted_count = 0;          // ones in admitted
  std::vector<int> row_first, row_last;  // per row: first, last admitted ix (first > last: none)
  int positions() const { return (x_max - x_min + 1) * (y_max - y_min + 1); }
};

// Slices from max_depth_m to min_depth_m whose head is min_head_px..max_head_px wide (eq. 5).
std::vector<HeadSlice> build_slices(const LocatorCamera& cam, cv::Size grid, int subsample,
                                    const HeadLocatorOptions& options);

// Eq. 4 as a look-up table per slice: a window is admitted if its head centre lies between the
// height bounds above plane for some depth of the slice. Returns the admitted positions.
long long build_geometry_tables(std::vector<HeadSlice>& slices, const cv::Vec4d& plane,
                                const LocatorCamera& cam, int subsample,
                                const HeadLocatorOptions& options);

// Step 1: the search grid images.
struct GridImages {
  cv::Mat skin;           // CV_8UC1, 1 = skin, grid pixels
  cv::Mat depth;          // CV_32FC1 disparity, 0 where invalid
  cv::Mat skin_depth;     // the same, 0 also where not near skin (skin_filtered_shape)
  cv::Mat skin_integral;  // CV_32S integral image of skin
  // row_value_ranges of depth and skin_depth (the slices' masks skip the rows outside them).
  std::vector<cv::Vec2f> depth_rows, skin_depth_rows;
};
GridImages make_grid_images(const cv::Mat& disparity, const cv::Mat& skin, int subsample,
                            const HeadLocatorOptions& options);

struct SearchCandidate {
  int slice = 0;
  int x = 0, y = 0;  // window top-left, grid pixels
  double score = 0;
  bool depth_only = false;  // found in the slice without the skin filter
};

struct SliceSearchCounts {
  bool searched = false;
  long long windows_total = 0, windows_in_geometry = 0, windows_scored = 0;
};

// The slice's pixels of depth_image (CV_32FC1): mask (CV_8UC1, 255 where d_lo < d <= d_hi, else
// 0; NaN is outside) and the bounding box of its non-zero pixels (empty if none). One pass; the
// same mask and box as cv::inRange(depth_image, nextafter(d_lo, +inf), d_hi) followed by
// cv::boundingRect (tests/head/head_stages_test.cc compares them).
// row_ranges (optional, row_value_ranges of depth_image): a row whose values all lie outside
// (d_lo, d_hi] is written as zeros without comparing its pixels; the same mask and box.
cv::Rect slice_mask(const cv::Mat& depth_image, float d_lo, float d_hi, cv::Mat& mask,
                    const std::vector<cv::Vec2f>* row_ranges = nullptr);
// Per row of depth_image (CV_32FC1), the least and the largest value that is not NaN
// (+inf, -inf for a row of NaN only).
std::vector<cv::Vec2f> row_value_ranges(const cv::Mat& depth_image);

// search_slice's buffers, kept from one slice to the next (the slices of a frame have the grid's
// size: no allocation, no fresh pages for each slice).
struct SliceSearchScratch {
  cv::Mat mask, integral;
  std::vector<float> score_map;
  std::vector<int> band;  // a window row's column sums of the slice
};

// Steps 4-6 on one slice: the score s = t C + (1 - t) P of every admitted window over the slice
// of depth_image (GridImages::skin_depth or ::depth) with enough slice pixels, and its local
// maxima >= score_threshold appended to out.
// row_ranges: as slice_mask's (GridImages::skin_depth_rows or ::depth_rows; may be nullptr).
// scratch (optional): buffers to reuse; the results do not depend on it.
SliceSearchCounts search_slice(const HeadSlice& slice, int index, const cv::Mat& depth_image,
                               const cv::Mat& skin_integral, const HeadLocatorOptions& options,
                               bool depth_only, std::vector<SearchCandidate>* out,
                               const std::vector<cv::Vec2f>* row_ranges = nullptr,
                               SliceSearchScratch* scratch = nullptr);

// The head box (the silhouette's ellipse) of a candidate window, full-resolution pixels.
cv::Rect candidate_box(const SearchCandidate& c, const HeadSlice& slice,
                       const SilhouetteGeometry& geo, int subsample);

// THE suppression rule: a box at depth z is suppressed by a kept head whose box overlaps it by
// more than nms_overlap of the smaller box, at a depth within one slice thickness.
bool overlaps_kept(const cv::Rect& box, double z, const std::vector<HeadDetection>& kept,
                   const HeadLocatorOptions& options);

// What verification measures of a candidate, on measured disparities only (invalid pixels of the
// disparity handed in are skipped everywhere).
struct HeadMeasurements {
  cv::Point2d centre;        // centroid of the in-slice pixels of the head ellipse, px
  double rx = 0, ry = 0;     // the ellipse's half axes, px
  int count = 0;             // in-slice measured pixels in the ellipse
  double visible_share = 1;  // share of the ellipse in the measurable image (visible_region)
  // The share of center_depth_offset_m behind z_surface the centre lies (1 unless the head is
  // cut by visible_region's border: its measured part lies nearer its rim; border_centre only).
  double centre_offset_share = 1;
  double z_surface = 0;        // their median depth, metres
  double spread_m = 0;         // p90 - p10 of their depths, metres
  bool relief_fitted = false;  // the block-matching relief fit had enough interior pixels
  double relief_m = 0, relief_t = 0;
  double coef[4] = {0, 0, 0, 0};      // d = a0 + a1 du + a2 dv + k rho^2 (block matching)
  std::vector<cv::Point> fit_pixels;  // the ellipse (rho <= 0.95) for the photometric fit
  double width_ratio = 0, side_fill = 0, above_fill = 0;
  double below_fill = 1;  // 1: unknown
  double level_share = 0;
  std::array<float, kShapeCells> shape_dz{}, shape_measured{};  // measure_shape
};

// Everything the measurements read.
struct MeasureInput {
  const cv::Mat& disparity;  // CV_32FC1, invalid (+inf/NaN/<= 0) where not measured
  LocatorCamera cam;
  const HeadLocatorOptions& options;
  std::optional<cv::Vec4d> floor;  // n.x + d = 0, n up
};

// The part of the image a head of disparity up to d_max can be measured in: the image, and with
// border_centre only the columns from d_max + matching_radius_px on (what the right camera sees
// of a surface at that disparity; left of it the engine measures nothing, or a capped value).
cv::Rect visible_region(const MeasureInput& in, double d_max);
// The centroid and depths of the in-slice pixels (disparity in (d_lo, d_hi]) of the ellipse of
// box, recentred twice. An ellipse cut by visible_region's border is recentred by the centroid
// of its measured pixels plus the offset of its visible part's centroid from its centre (a head
// cut by the border keeps its centre; only measured pixels are read). nullopt when fewer than
// max(12, 0.2 x the ellipse's visible area, at least half the ellipse's) are measured.
std::optional<HeadMeasurements> measure_centre(const MeasureInput& in, const cv::Rect& box,
                                               float d_lo, float d_hi);
// The same with the plain pixel loop measure_centre's faster one replaced (tests compare them).
std::optional<HeadMeasurements> measure_centre_reference(const MeasureInput& in,
                                                         const cv::Rect& box, float d_lo,
                                                         float d_hi);
// Relief: least squares d = a0 + a1 du + a2 dv + k rho^2 over rho < 0.85, away from depth edges.
void measure_relief(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m);
// The same with the plain pixel loop measure_relief's faster one replaced (tests compare them).
void measure_relief_reference(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m);
// Width ratio and the fuller side strip at the head's depth.
void measure_width_and_sides(const MeasureInput& in, HeadMeasurements& m);
// The strip above the head: not farther than the head.
void measure_above(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m);
// The shoulder strip under the head (the body test).
void measure_below(const MeasureInput& in, HeadMeasurements& m);
// A level surface beside the head at its height (needs the floor).
void measure_level(const MeasureInput& in, const cv::Vec3d& centre_3d, HeadMeasurements& m);
// The depth shape around the head (HeadDetection::shape_dz, shape_measured): each cell of the
// metric window (kShapeWidthM x (kShapeAboveM + kShapeBelowM) at the head's surface depth
// z_surface, centred on m.centre horizontally) is sampled on a kShapeSamples x kShapeSamples
// grid of pixels; a sample is measured when in the image, right of unreliable_left_px and
// valid in the disparity; dz is the median of fb / d - z_surface over the measured samples.
// The cost is the same at every scale: kShapeCells x kShapeSamples^2 pixel reads.
inline constexpr int kShapeSamples = 5;
void measure_shape(const MeasureInput& in, HeadMeasurements& m);
// All of them for the candidate's box (nullopt: too few in-slice pixels).
std::optional<HeadMeasurements> measure_head(const MeasureInput& in, const cv::Rect& box,
                                             const HeadSlice& slice);
// measure_head in two parts, the same measurements: first the centre, the block-matching relief,
// the width and side strips, above and below, then the level surface and the depth shape (the
// level surface is the costliest measurement). The locator asks the verifier between them
// whether the rest could still make a head.
std::optional<HeadMeasurements> measure_head_first(const MeasureInput& in, const cv::Rect& box,
                                                   const HeadSlice& slice);
void measure_head_rest(const MeasureInput& in, HeadMeasurements& m);
// The head's centre in the left camera frame (metres): the measured image centre at the surface
// depth plus center_depth_offset_m (scaled by centre_offset_share for a head cut by the border).
cv::Vec3d head_centre_left(const HeadMeasurements& m, const LocatorCamera& cam,
                           const HeadLocatorOptions& options);

// Why a candidate is not a head (kNone: it is).
enum class Rejection {
  kNone,
  kScore,
  kSize,
  kOnSurface,
  kNoBody,
  kCovered,
  kHeight,
  kLevel,
  kFlat,
  kTooDeep,
  kInside,
  kHaar,
  kNoDepth,
  kBelow,
  kVerifier,
  kMeasured,  // kMeasureOnly: measured, not decided
};
const char* rejection_name(Rejection r);  // "score", "no body", ... as HeadDetection::rejected_by
void count_rejection(HeadRejections& counts, Rejection r);
// Every count of b added to a's (the rejections of candidates verified apart, taken together).
void add_rejection_counts(HeadRejections& a, const HeadRejections& b);

// The decision, cheapest tests first, on a detection with its measurements filled in:
// score terms, size, side strips, body, above, height (only with a floor), level surface ...
Rejection decide_shape(const HeadDetection& det, bool floor_known,
                       const HeadLocatorOptions& options);
// ... then, after the (costly) photometric relief, relief and depth.
Rejection decide_relief(const HeadDetection& det, bool relief_fitted, double spread_m,
                        const HeadLocatorOptions& options);
// A centre (px) at depth z inside an accepted head's box at a similar depth (0.3 m).
bool inside_an_accepted_head(const cv::Point2d& centre, double z,
                             const std::vector<HeadDetection>& heads);

}  // namespace headloc
