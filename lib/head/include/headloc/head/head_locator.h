// Head localization by depth-sliced head-silhouette correlation fused with skin colour
// (stereo-color-face-localization.txt, section III), with the geometric constraints of
// geometric-constraints-face-detection.txt (eqs. 4-7) and the depth verification of
// depth-verified-tracking-head-pose.txt (III.A).
//
// Inputs: the rectified left image, its disparity (DESIGN.md: float px, +inf invalid) and the skin
// mask (255 skin, after the classifier's dilation). Steps:
//  1. Skin-filtered depth: only pixels near skin (the skin mask grown by skin_filter_dilation_px,
//     16 px by default) with a valid disparity take part. The seed keeps only skin pixels (one
//     3x3 dilation); on rendered scenes that finds 71% of the heads as candidates, the grown mask
//     99.8% (docs/head.md): the face alone is not head-shaped, the head around it is.
//  2. Depth slices [z - T/2, z + T/2] (T = slice_thickness_m, about 400 mm), centres z from far to
//     near in steps of slice_step_m (half the thickness by default, so a head is never cut in two).
//  3. The head-and-neck silhouette of the seed's Fig. 7 (head width a ~ 200 mm, height b ~ 300 mm,
//     in a window of 1.2a x 1.2b), reprojected at each slice's depth: an ellipse of a x 0.8b whose
//     top is 0.1b below the window's top, and a neck 0.5a wide from the ellipse's lower part to the
//     window's bottom. The model M is binary; it is stored as horizontal bands of constant row
//     runs (at most max_model_bands), i.e. as a union of rectangles.
//  4. Normalised correlation of the binarised slice I (near skin AND in slice) with M over the N
//  pixels
//     of the window W at (u, v):
//        C(u, v) = (S_IM - S_I S_M / N) / sqrt((S_II - S_I^2 / N) (S_MM - S_M^2 / N)),
//     the Pearson correlation of I and M. The seed's eq. 9 prints the numerator as
//     sum IM - sum I sum M and the variances as sum I^2 - (sum I)^2, i.e. without the 1/N terms;
//     that expression is not a correlation (it is not scale-free and is almost always negative), so
//     headloc uses the correct one. For binary I and M: S_II = S_I, S_MM = S_M = the model's area,
//     S_I is one box sum of an integral image, S_IM the sum of box sums over the model's
//     rectangles. C = 0 where either variance is 0.
//  5. Score (eq. 10): s = t C + (1 - t) P, P the share of skin pixels in the window.
//  6. Every head, not just the best: local maxima above score_threshold in every slice, then
//     non-maximum suppression across positions and slices (a candidate whose head box overlaps an
//     accepted, better one by more than nms_overlap of the smaller box is dropped).
//  7. 3D centre: median depth of the in-slice pixels inside the head ellipse plus
//     center_depth_offset_m (the median visible surface of an ellipsoid lies ~0.7 of its half
//     depth in front of its centre), on the ray through their centroid.
//  8. Geometry (Dixon et al. eq. 4): with the floor plane n.x + d = 0 (rig, or fitted to the
//     disparity by RANSAC: floor_fit.h, which refuses a plane it cannot see), a window is searched
//     only if its head centre could lie between min_head_height_m and max_head_height_m above the
//     floor for some depth in the slice. Since the height is linear in the pixel's column, this is
//     one column interval per slice and row: a look-up table built once per rig and image size.
//     Without a floor (none in the rig, the fit refused) there is no height gate at all. Eq. 5
//     (sizes) fixes the slices: only depths whose head window is between min_head_px and
//     max_head_px wide are searched.
//  9. Verification (III.A): a candidate is rejected if C < min_correlation or P > max_skin_share
//     (a window of nothing but skin is a hand, an arm or cloth), if its depth relief (how much
//     nearer its centre is than its rim, from a least-squares fit of disparity = plane + k rho^2
//     over the head ellipse, away from depth edges) is below min_relief_m or below min_relief_t
//     standard errors (a poster, a screen) or above max_relief_m, if the in-slice
//     depth spread (p90 - p10) exceeds max_depth_spread_m (too deep), if its measured width does
//     not fit its depth (ratio outside min/max_width_ratio), if the strips beside the head are
//     mostly at the head's own depth (a face printed on a larger board or wall), if the strip
//     above it is not farther than the head (a head is the top of a person: this rejects
//     shoulders and chests), if the strip where its shoulders would be (0.30..0.55 m under it
//     along the floor's up direction) is mostly far behind it (a face on a board in the air: a
//     head sits on a body), if its centre is outside the height range above the floor, if a
//     level surface lies just beside it at its own height (the top of a box whose corner is
//     head-shaped in depth), or if its centre lies inside an accepted head's box at a similar
//     depth. Candidates are verified in
//     score order, and only accepted heads suppress others (a rejected candidate does not hide a
//     good neighbour). Last, one head per person (beyond the seeds): of two accepted heads whose
//     floor projections are within same_person_radius_m, the lower one (by min_head_gap_m or
//     more) is the shoulder of the other's body, and is dropped.
// 10. Optional confirmation by OpenCV's Haar frontal-face cascade inside the head box.
//
// The search runs on the images subsampled by search_subsample (2: 320x240 for 640x480); the
// centre and the verification use the full-resolution disparity, on measured pixels only (with
// the engine's validity mask, interpolated disparities are never measured on).
//
// Heads without skin (the back of a head, a hard hat, a greyscale camera): with depth_only_search
// the slices are searched a second time without the skin filter (I = in slice); such candidates
// have P ~ 0, so their score s = t C is lower, and they pass the same verification.
//
// Each step is a function of head_stages.h with its own test.
#pragma once

#include <array>
#include <filesystem>
#include <iosfwd>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/head/floor_fit.h"
#include "headloc/head/silhouette.h"
#include "headloc/head/surface_fit.h"

namespace headloc {

struct HeadVerifier;  // head_verifier.h
// The model compiled in from models/head_verifier.yml (head_verifier.h), nullptr if none.
std::shared_ptr<const HeadVerifier> shipped_head_verifier();

// How verification decides (step 9).
enum class HeadDecision {
  kVerifier,     // the learned, calibrated verifier (head_verifier.h): p >= its threshold
  kHandCuts,     // the reference path: the chain of hand-set cuts below
  kMeasureOnly,  // measure every candidate, accept none (collecting the verifier's training data:
                 // every measured candidate goes to HeadLocatorResult::rejected)
};

struct HeadLocatorOptions {
  // Model (seed Fig. 7).
  double head_width_m = 0.20;   // a, metres; 0.05..0.5
  double head_height_m = 0.30;  // b (head and neck), metres; 0.05..0.6
  double window_scale = 1.2;    // window = window_scale a x window_scale b; 1..2
  int max_model_bands = 24;     // silhouette rows are grouped into at most this many bands; 4..256

  // Slices.
  double slice_thickness_m = 0.40;      // T, metres; 0.05..2
  double slice_step_m = 0.20;           // between slice centres, metres; 0.02..T
  double min_depth_m = 0.7;             // nearest slice centre, metres; > 0
  double max_depth_m = 5.0;             // farthest slice centre, metres; > min_depth_m
  int search_subsample = 2;             // search grid = image / this; 1..4
  bool skin_filtered_shape = true;      // I = (grown) skin AND in slice (the seed); false: in slice
  double skin_filter_dilation_px = 16;  // the skin mask is grown by this radius before it filters
                                        // the depth, full-resolution pixels; 0..200
  int search_stride = 2;                // window positions every this many grid pixels; 1..8
  double min_fill = 0.25;  // skip windows whose slice pixels are below this share of the
                           // model's area (cheap box-sum test); 0..1

  // Score (eq. 10).
  double t = 0.7;                 // weight of the shape term C against the skin share P; 0..1
  double score_threshold = 0.48;  // candidates need s >= this; -1..1 (chosen on the tuning
                                  // scenes with models/skin_workcell.yml: docs/head.md)
  bool depth_only_search = true;  // also search each slice without the skin filter
  double depth_only_score_threshold = 0.48;  // s >= this for those (s = t C + (1 - t) P, P ~ 0
                                             // without skin: C >= 0.69 at t = 0.7); -1..1
  double depth_only_max_skin_share = 1;      // ... in windows whose skin share P is at most this.
                                             // 1 (all): at 0.1 the pass is 10% faster but loses
                                             // the near faces the rule skin half sees (seeds
                                             // 5000..5199, 1-2 m: 73 -> 67 of 76); 0..1
  double nms_overlap = 0.3;  // drop a candidate overlapping a better one by more than this
                             // share of the smaller head box; 0..1

  // Centre.
  double center_depth_offset_m = 0.075;  // added to the median surface depth, metres; 0..0.3
  // The centre's second pass reads only the pixels from the front of the in-slice depths (their
  // 10th percentile) to this far behind it: a wall, a shelf or the person's own back or arms in
  // the 0.4 m slice behind the head no longer pull its centre and median depth backwards (and
  // sideways). 0: the whole slice (before 2026-12-24); metres, 0..2.
  double centre_front_window_m = 0;
  // A head cut by the border of what the cameras measure (the image's right edge, and on the
  // left column d + matching_radius_px, where the right camera's view of its depth begins):
  // its centre from the far edge of its visible part (one half axis inside it), its width from
  // its visible half, its measured fill and pixel count over its visible part, the centre
  // offset of a head cut beyond its centre scaled (head_stages.h measure_centre). Only measured
  // pixels are read. false: the centroid of the visible part, which lies inside by the cut. Off
  // everywhere (the workcell preset too): cut at the image's edges it changed nothing on the
  // TRAIN check scenes and lost 3 TEST heads; cut at d + r, on the TRAIN-family border
  // development set it found 37.2% of the heads against 41.9% off, with more false heads (the
  // verifier never saw a cut head; docs/head.md).
  bool border_centre = false;
  // With border_centre: the disparity engine's block radius. A left pixel at column u is matched
  // at disparities up to u - r only (the right camera sees a point of disparity d from column
  // d + r on), so a head of disparity d is cut at column d + r, not at the image's edge: its
  // pixels left of that are unmeasured, or measured wrong (capped). head_options_for sets it to
  // the engine's block / 2; pixels, >= 0.
  int matching_radius_px = 0;

  // Geometry (Dixon et al. eqs. 4-7).
  bool use_geometry = true;    // prune windows by head height above the floor
  bool estimate_floor = true;  // fit the floor to the disparity if the rig has none
  FloorFitOptions floor_fit;   // ... and when the fit refuses a plane (floor_fit.h)
  // Head centre above the floor, metres. 0.5 covers a crouching or kneeling adult (head centre
  // about 0.7-1.3 m) and a child sitting on the floor (about 0.6 m), with 0.1-0.2 m for the
  // floor's error; 2.1 a 2.0 m tall person (head centre about 1.9 m) on tiptoe or wearing a
  // hard hat. Only a person lying on the floor is below it.
  double min_head_height_m = 0.5;
  double max_head_height_m = 2.1;  // metres; > min_head_height_m
  int min_head_px = 8;             // head width a in full-resolution pixels; 2..
  int max_head_px = 400;           // >= min_head_px

  // Verification (depth-verified-tracking-head-pose.txt III.A).
  bool verify = true;
  HeadDecision decision = HeadDecision::kVerifier;
  // The verifier of kVerifier (the shipped one by default; must be set for kVerifier).
  std::shared_ptr<const HeadVerifier> verifier = shipped_head_verifier();
  double verifier_threshold = -1;  // p of a head at least this; < 0: the model's own threshold
                                   // (chosen for its stated false-head rate; with a banded
                                   // model, HeadVerifier::threshold_at the candidate centre's
                                   // depth); >= 0: this one for every candidate; -1..1
  // The hand-set cuts of the reference path (kHandCuts) follow; with kVerifier the search and
  // suppression options above still apply, and these are not used.
  double min_relief_m = 0.012;  // centre-to-rim relief, metres: flatter is a poster; >= 0
  double min_relief_t = 3;      // relief over its standard error at least this (a flat board
                                // far away has noisy relief, not significant relief); >= 0
  // ... or, when the photometric fit ran and fell short of that, the block-matching relief is
  // clearly convex (at least agreed_relief_m and agreed_block_relief_t standard errors) and the
  // photometric fit does not rule that out: its relief plus photometric_veto_se of its standard
  // errors reaches agreed_relief_m. A head beyond 3.5 m has about 0.25 px of relief, where the
  // photometric fit is often too noisy to say anything (then block matching decides), while a flat
  // board that block matching makes look convex is measured flat, precisely, and vetoed.
  double agreed_block_relief_t = 5;  // >= 0
  double agreed_relief_m = 0.015;    // metres, >= 0
  double photometric_veto_se = 2;    // >= 0
  int relief_edge_margin_px = 4;     // the relief fit skips pixels this close to a depth edge
                                     // (about half the SAD block), full-resolution px; 0..32
  double max_relief_m = 0.25;        // more is not a head; > min_relief_m
  double max_depth_spread_m = 0.30;  // p90 - p10 of the head's in-slice depths, metres; > 0
  double min_width_ratio = 0.7;      // measured / expected head width; 0..1
  double max_width_ratio = 1.5;      // > 1
  double max_side_fill = 0.45;       // share of in-depth pixels in the strips beside the head; 0..1
  double min_correlation = 0.5;      // shape term C of a head at least this; -1..1
  double min_skin_share = 0;         // P of a head at least this: a window with almost no skin is a
                                     // shoulder or the back of a body; 0..max_skin_share
  double max_skin_share = 0.65;  // P of a head at most this: a window that is nearly all skin is a
                                 // hand, an arm or skin-coloured cloth (hair and background
                                 // surround a face); 0..1
  double max_above_fill = 0.12;  // share of in-depth pixels in the strip above the head (a head
                                 // is the top of a person: more is a body part); 0..1
  double max_level_share = 0.012;  // share of the head's surroundings (a window 1.1 m wide, from
                                   // 0.55 m above to 0.15 m below its centre) that is a surface at
                                   // the head's height (-0.10..+0.06 m) just beside it (0.17..0.32
                                   // m from its centre, horizontally): the top of a box or a
                                   // machine, whose corner is head-shaped in depth (needs the
                                   // floor); 0..1
  double min_below_fill = 0.4;  // share of the shoulder strip under the head that is at the head's
                                // depth or nearer (a head sits on a body; a face on a board in the
                                // air has the room behind it); 0..1
  double body_depth_tolerance_m = 0.40;  // "at the head's depth": at most this much farther; > 0
  double same_person_radius_m = 0.40;    // one head per person: of two accepted heads whose floor
                                         // projections are closer than this, the lower one is a
                                         // shoulder or chest of the other's body and is dropped
                                         // (needs the floor); metres, 0 = off; 0..1
  double min_head_gap_m = 0.12;          // ... when it is at least this much lower; metres, >= 0
  int unreliable_left_px = 0;  // columns at the left edge whose disparity is not measured (the
                               // SAD search range: the left view sees them, the right does
                               // not); the side strips ignore them. The pipeline sets it to the
                               // engine's max_disparity; 0..image width

  bool photometric_relief = true;  // measure the relief by the photometric surface fit of
                                   // surface_fit.h when the right image is given (else, and
                                   // when that fit fails, from the block-matching disparity)
  SurfaceFitOptions surface_fit;
  // kVerifier without keep_rejected: reject a candidate as soon as no value of the measurements
  // still to take could make it a head: after measure_head_first when
  // HeadVerifier::max_probability_over_deferred is below the threshold (no level surface, depth
  // shape or photometric fit), else after the level and shape ones when
  // max_probability_over_photometric is (no photometric fit). The same
  // heads and rejection counts; only a rejected candidate's measurements are not all taken.
  // false: measure and fit every candidate (the reference the tests compare against).
  bool skip_futile_measurements = true;

  bool keep_rejected = false;  // fill HeadLocatorResult::rejected (evaluation, tuning)
  // The slices are searched side by side on this many of OpenCV's threads (the same candidates in
  // the same order as with 1); 1..64. head_options_for takes the disparity engine's count.
  int threads = 1;

  // Haar confirmation (OpenCV frontal-face cascade inside the head box); empty = off.
  std::filesystem::path haar_cascade;

  // The defaults balance finding every person (a missed person is the dangerous error) against
  // false heads. This preset gives up 1-2% of the heads for fewer false heads (docs/head.md):
  // score >= 0.50, skin share >= 0.10, side strips <= 0.30, relief >= 4 standard errors.
  static HeadLocatorOptions few_false_heads();

  // Throws OptionError naming the field and the value.
  void validate() const;
};

// The candidate's depth shape for the verifier (measure_shape, head_stages.h): a grid of
// kShapeRows x kShapeCols cells on a metric window around the head centre, 0.6 m wide and 0.8 m
// tall (0.2 m above the centre to 0.6 m below it in the image: head, neck, shoulders, chest),
// so the same cell holds the same part of a person for every focal length, baseline and distance.
inline constexpr int kShapeCols = 5, kShapeRows = 6, kShapeCells = kShapeCols * kShapeRows;
inline constexpr double kShapeWidthM = 0.6, kShapeAboveM = 0.2, kShapeBelowM = 0.6;

struct HeadDetection {
  cv::Rect box;            // head box (the model's ellipse a x 0.8b), left rectified pixels
  cv::Vec3d center_left;   // head centre, metres, left rectified frame
  double score = 0;        // s of eq. 10
  double correlation = 0;  // C
  double skin_share = 0;   // P
  double relief_m = 0;     // measured centre-to-rim relief (verification), metres
  double relief_t = 0;     // relief over its standard error
  bool relief_photometric = false;  // relief_m, relief_t from the photometric surface fit
  double relief_se_m = 0;           // the photometric relief's standard error, metres
  double relief_block_m = 0, relief_block_t = 0;  // the same from the block-matching disparity
  double width_ratio = 0;                         // measured / expected width
  double side_fill = 0;                           // share of in-depth pixels beside the head
  double above_fill = 0;                          // share of in-depth pixels above the head
  double level_share = 0;  // share of the surroundings that is a surface at the head's height
                           // just beside it (0 without a floor)
  double below_fill = 1;   // share of the shoulder strip at the head's depth or nearer (1: unknown)
  double height_m = std::numeric_limits<double>::quiet_NaN();  // above the floor, if known
  int slice = 0;                                               // slice index (0 = farthest)
  bool haar_confirmed = false;                                 // set only when the cascade is used
  bool depth_only = false;     // found by the search without the skin filter
  bool relief_fitted = false;  // the block-matching relief fit had enough interior pixels
  double depth_spread_m = 0;   // p90 - p10 of the in-slice depths in the head ellipse
  double measured_fill = 0;    // measured in-slice pixels / the ellipse's area
  // Per shape cell (row-major, top row first): the median measured depth minus the head's
  // surface depth, metres, clamped to -1..1 (0 where shape_measured is 0), and the share of the
  // cell's samples that are measured (in the image and valid in the disparity's mask).
  std::array<float, kShapeCells> shape_dz{}, shape_measured{};
  double probability = -1;       // the verifier's calibrated p (-1: not computed)
  const char* rejected_by = "";  // in HeadLocatorResult::rejected: the test it failed
};
std::ostream& operator<<(std::ostream& os, const HeadDetection& head);

// The relief test of step 9 on a candidate's measured relief (relief_m, relief_t, and with
// relief_photometric also relief_se_m and relief_block_m, relief_block_t): relief_m >= min_relief_m
// at >= min_relief_t standard errors, or the agreed rule (agreed_block_relief_t, agreed_relief_m,
// photometric_veto_se) for heads too far for the photometric fit to be significant.
bool relief_is_convex(const HeadDetection& head, const HeadLocatorOptions& options);

// One head per person (step 9's last rule): removes from heads (kept in order) every head whose
// floor projection is within options.same_person_radius_m of a head at least
// options.min_head_gap_m higher, and returns the removed ones (rejected_by "below a head").
// floor_plane = (n, d) with unit n pointing up.
std::vector<HeadDetection> drop_lower_heads_of_same_person(std::vector<HeadDetection>& heads,
                                                           const cv::Vec4d& floor_plane,
                                                           const HeadLocatorOptions& options);

// Why candidates were dropped, for evaluation and tuning.
struct HeadRejections {
  int score = 0;       // C below min_correlation or P above max_skin_share
  int flat = 0;        // relief below min_relief_m
  int too_deep = 0;    // relief above max, or depth spread above max
  int size = 0;        // width ratio outside the range
  int on_surface = 0;  // side strips at the head's depth
  int covered = 0;     // the strip above the head is at the head's depth
  int inside = 0;      // inside an accepted head
  int below = 0;       // under a higher head of the same person (a shoulder)
  int no_body = 0;     // nothing at the head's depth where its shoulders would be
  int level = 0;       // a level surface (a box top) beside the head at its height
  int height = 0;      // 3D centre outside the height range
  int haar = 0;        // no face found by the cascade
  int no_depth = 0;    // too few in-slice pixels at full resolution
  int verifier = 0;    // the verifier's p below its threshold (kVerifier)
};

struct HeadLocatorTiming {
  double prepare_ms = 0;  // subsampling, slice labels, skin integral, floor fit
  double search_ms = 0;   // integral images and correlation over all slices
  double verify_ms = 0;   // NMS, centres, verification, Haar
  double total_ms = 0;
};

struct HeadLocatorResult {
  std::vector<HeadDetection> heads;       // best score first
  std::vector<HeadDetection> candidates;  // after NMS, before verification (for evaluation)
  std::vector<HeadDetection> rejected;    // verified and rejected (options.keep_rejected only)
  HeadRejections rejections;
  // Of rejections.verifier (options.skip_futile_measurements): rejected before the level and
  // shape measurements (rest_skipped), and after them without the photometric fit.
  int rest_skipped = 0, photometric_skipped = 0;
  int slices_searched = 0;               // slices with enough skin-and-depth pixels
  long long windows_total = 0;           // window positions over all slices searched (no pruning)
  long long windows_in_geometry = 0;     // of those, inside the geometry look-up table
  long long windows_scored = 0;          // of those, passing the fill test and scored (C, P)
  bool floor_known = false;              // a floor plane was used (rig or fitted)
  std::optional<cv::Vec4d> floor_plane;  // the plane used, n.x + d = 0, left rectified frame
  std::string floor_refused;             // why the fit gave no plane ("" with a rig floor)
  HeadLocatorTiming timing;
};

// Locates heads; built once per rig and options (the silhouettes and look-up tables are
// precomputed). locate() is const and can be called from several threads.
class HeadLocator {
 public:
  // Throws OptionError for bad options, Error for a rig that fails validation, FileError for a
  // cascade file that cannot be loaded.
  HeadLocator(const Rig& rig, const HeadLocatorOptions& options = {});
  ~HeadLocator();
  HeadLocator(HeadLocator&&) noexcept;
  HeadLocator& operator=(HeadLocator&&) noexcept;

  // left_bgr: 8-bit BGR (or grey) rectified left image; disparity: CV_32FC1 (+inf/NaN/<= 0
  // invalid); skin: CV_8UC1 (non-zero = skin). All three of the rig's image size, else Error
  // naming the input ("disparity is 320x240, the rig is for 640x480"). No valid
  // disparity gives an empty head list; no skin only the heads of the depth-only pass.
  // right_bgr (optional, the rectified right image of the same pair): with it and
  // photometric_relief, the relief test uses the photometric surface fit (surface_fit.h).
  // valid (optional, CV_8UC1 of the image size, DisparityResult::valid): the pixels that were
  // measured; verification and the floor fit read only those (the search uses the dense map).
  HeadLocatorResult locate(const cv::Mat& left_bgr, const cv::Mat& disparity, const cv::Mat& skin,
                           const cv::Mat& right_bgr = cv::Mat(),
                           const cv::Mat& valid = cv::Mat()) const;

  const HeadLocatorOptions& options() const;
  const Rig& rig() const;

  // Window positions the geometry table admits / all positions, over all slices (the share of the
  // search the constraints leave, for a known floor).
  double geometry_admitted_share() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace headloc
