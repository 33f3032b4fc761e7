#include "headloc/head/head_locator.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <ostream>
#include <set>
#include <string>
#include <tuple>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"
#include "headloc/head/head_kernels.h"
#include "headloc/head/head_stages.h"
#include "headloc/head/head_verifier.h"

namespace headloc {
namespace {

std::string str(double v) { return fixed(v, 6); }

}  // namespace

// One head per person: the lower of two accepted heads standing on nearly the same floor spot is
// a shoulder or the chest of the higher one's body (heads of different people are at least a
// shoulder width apart). Heads stay in score order.
std::vector<HeadDetection> drop_lower_heads_of_same_person(std::vector<HeadDetection>& heads,
                                                           const cv::Vec4d& floor_plane,
                                                           const HeadLocatorOptions& o) {
  const cv::Vec3d n(floor_plane[0], floor_plane[1], floor_plane[2]);
  std::vector<bool> drop(heads.size(), false);
  for (size_t i = 0; i < heads.size(); ++i) {
    const HeadDetection& low = heads[i];
    for (size_t j = 0; j < heads.size() && !drop[i]; ++j) {
      if (j == i) continue;
      const cv::Vec3d d = heads[j].center_left - low.center_left;
      const double up = d.dot(n);  // how much higher j is
      if (up >= o.min_head_gap_m && cv::norm(d - up * n) < o.same_person_radius_m) drop[i] = true;
    }
  }
  std::vector<HeadDetection> kept, dropped;
  for (size_t i = 0; i < heads.size(); ++i) {
    if (drop[i]) {
      heads[i].rejected_by = "below a head";
      dropped.push_back(heads[i]);
    } else {
      kept.push_back(heads[i]);
    }
  }
  heads = std::move(kept);
  return dropped;
}

bool relief_is_convex(const HeadDetection& h, const HeadLocatorOptions& o) {
  if (h.relief_m >= o.min_relief_m && h.relief_t >= o.min_relief_t) return true;
  // A head too far for the photometric fit to be significant passes when block matching finds it
  // clearly convex and the photometric fit does not rule that out.
  return h.relief_photometric && h.relief_block_t >= o.agreed_block_relief_t &&
         h.relief_block_m >= o.agreed_relief_m &&
         h.relief_m + o.photometric_veto_se * h.relief_se_m >= o.agreed_relief_m;
}

std::ostream& operator<<(std::ostream& os, const HeadDetection& h) {
  return os << "head{box " << h.box << ", centre " << h.center_left << ", score " << h.score
            << " (C " << h.correlation << ", P " << h.skin_share << "), relief " << h.relief_m
            << " m, width ratio " << h.width_ratio << ", side fill " << h.side_fill
            << ", above fill " << h.above_fill << ", below fill " << h.below_fill
            << ", level share " << h.level_share << ", p " << h.probability << "}";
}

HeadLocatorOptions HeadLocatorOptions::few_false_heads() {
  HeadLocatorOptions o;
  o.decision = HeadDecision::kHandCuts;  // a setting of the hand-set cuts
  o.score_threshold = 0.50;
  o.min_skin_share = 0.10;
  o.max_side_fill = 0.30;
  o.min_relief_t = 4;
  return o;
}

void HeadLocatorOptions::validate() const {
  require_option(head_width_m >= 0.05 && head_width_m <= 0.5, "head_width_m", str(head_width_m),
                 "0.05..0.5");
  require_option(head_height_m >= 0.05 && head_height_m <= 0.6, "head_height_m", str(head_height_m),
                 "0.05..0.6");
  require_option(window_scale >= 1 && window_scale <= 2, "window_scale", str(window_scale), "1..2");
  require_option(max_model_bands >= 4 && max_model_bands <= 256, "max_model_bands",
                 std::to_string(max_model_bands), "4..256");
  require_option(slice_thickness_m >= 0.05 && slice_thickness_m <= 2, "slice_thickness_m",
                 str(slice_thickness_m), "0.05..2");
  require_option(slice_step_m >= 0.02 && slice_step_m <= slice_thickness_m, "slice_step_m",
                 str(slice_step_m), "0.02..slice_thickness_m");
  require_option(min_depth_m > 0, "min_depth_m", str(min_depth_m), "> 0");
  require_option(max_depth_m > min_depth_m, "max_depth_m", str(max_depth_m), "> min_depth_m");
  require_option(search_subsample >= 1 && search_subsample <= 4, "search_subsample",
                 std::to_string(search_subsample), "1..4");
  require_option(skin_filter_dilation_px >= 0 && skin_filter_dilation_px <= 200,
                 "skin_filter_dilation_px", str(skin_filter_dilation_px), "0..200");
  require_option(threads >= 1 && threads <= 64, "threads", std::to_string(threads), "1..64");
  require_option(search_stride >= 1 && search_stride <= 8, "search_stride",
                 std::to_string(search_stride), "1..8");
  require_option(min_fill >= 0 && min_fill <= 1, "min_fill", str(min_fill), "0..1");
  require_option(t >= 0 && t <= 1, "t", str(t), "0..1");
  require_option(score_threshold >= -1 && score_threshold <= 1, "score_threshold",
                 str(score_threshold), "-1..1");
  require_option(depth_only_score_threshold >= -1 && depth_only_score_threshold <= 1,
                 "depth_only_score_threshold", str(depth_only_score_threshold), "-1..1");
  require_option(depth_only_max_skin_share >= 0 && depth_only_max_skin_share <= 1,
                 "depth_only_max_skin_share", str(depth_only_max_skin_share), "0..1");
  require_option(nms_overlap >= 0 && nms_overlap <= 1, "nms_overlap", str(nms_overlap), "0..1");
  require_option(center_depth_offset_m >= 0 && center_depth_offset_m <= 0.3,
                 "center_depth_offset_m", str(center_depth_offset_m), "0..0.3");
  require_option(max_head_height_m > min_head_height_m, "max_head_height_m", str(max_head_height_m),
                 "> min_head_height_m");
  require_option(min_head_px >= 2, "min_head_px", std::to_string(min_head_px), ">= 2");
  require_option(max_head_px >= min_head_px, "max_head_px", std::to_string(max_head_px),
                 ">= min_head_px");
  require_option(min_relief_m >= 0, "min_relief_m", str(min_relief_m), ">= 0");
  require_option(relief_edge_margin_px >= 0 && relief_edge_margin_px <= 32, "relief_edge_margin_px",
                 std::to_string(relief_edge_margin_px), "0..32");
  require_option(min_relief_t >= 0, "min_relief_t", str(min_relief_t), ">= 0");
  require_option(max_relief_m > min_relief_m, "max_relief_m", str(max_relief_m), "> min_relief_m");
  require_option(max_depth_spread_m > 0, "max_depth_spread_m", str(max_depth_spread_m), "> 0");
  require_option(min_width_ratio >= 0 && min_width_ratio <= 1, "min_width_ratio",
                 str(min_width_ratio), "0..1");
  require_option(max_width_ratio > 1, "max_width_ratio", str(max_width_ratio), "> 1");
  require_option(min_correlation >= -1 && min_correlation <= 1, "min_correlation",
                 str(min_correlation), "-1..1");
  require_option(min_skin_share >= 0 && min_skin_share <= max_skin_share, "min_skin_share",
                 str(min_skin_share), "0..max_skin_share");
  require_option(max_skin_share >= 0 && max_skin_share <= 1, "max_skin_share", str(max_skin_share),
                 "0..1");
  require_option(max_level_share >= 0 && max_level_share <= 1, "max_level_share",
                 str(max_level_share), "0..1");
  require_option(min_below_fill >= 0 && min_below_fill <= 1, "min_below_fill", str(min_below_fill),
                 "0..1");
  require_option(body_depth_tolerance_m > 0, "body_depth_tolerance_m", str(body_depth_tolerance_m),
                 "> 0");
  require_option(max_above_fill >= 0 && max_above_fill <= 1, "max_above_fill", str(max_above_fill),
                 "0..1");
  require_option(max_side_fill >= 0 && max_side_fill <= 1, "max_side_fill", str(max_side_fill),
                 "0..1");
  require_option(photometric_veto_se >= 0, "photometric_veto_se", str(photometric_veto_se), ">= 0");
  require_option(agreed_block_relief_t >= 0, "agreed_block_relief_t", str(agreed_block_relief_t),
                 ">= 0");
  require_option(agreed_relief_m >= 0, "agreed_relief_m", str(agreed_relief_m), ">= 0");
  try {
    surface_fit.validate();
  } catch (const OptionError& e) {
    throw OptionError(std::string("surface_fit.") + e.what());
  }
  try {
    floor_fit.validate();
  } catch (const OptionError& e) {
    throw OptionError(std::string("floor_fit.") + e.what());
  }
  require_option(centre_front_window_m >= 0 && centre_front_window_m <= 2, "centre_front_window_m",
                 str(centre_front_window_m), "0..2");
  require_option(same_person_radius_m >= 0 && same_person_radius_m <= 1, "same_person_radius_m",
                 str(same_person_radius_m), "0..1");
  require_option(min_head_gap_m >= 0, "min_head_gap_m", str(min_head_gap_m), ">= 0");
  require_option(matching_radius_px >= 0, "matching_radius_px", std::to_string(matching_radius_px),
                 ">= 0");
  require_option(unreliable_left_px >= 0, "unreliable_left_px", std::to_string(unreliable_left_px),
                 ">= 0");
  require_option(verifier_threshold <= 1, "verifier_threshold", str(verifier_threshold),
                 "< 0 (the model's) or 0..1");
  if (decision == HeadDecision::kVerifier) {
    require_option(verifier != nullptr, "verifier", "none",
                   "a model (decision = verifier; this build has no models/head_verifier.yml)");
    try {
      verifier->validate();
    } catch (const Error& e) {
      throw OptionError(std::string("verifier: ") + e.what());
    }
  }
}

struct HeadLocator::Impl {
  Rig rig;
  HeadLocatorOptions options;
  LocatorCamera cam;
  int s = 2;      // subsample
  cv::Size grid;  // search grid size
  SilhouetteGeometry geo{};
  std::vector<HeadSlice> slices;  // far to near; with the rig floor's tables
  long long admitted = 0, positions = 0;
  mutable std::mutex cascade_mutex;
  mutable cv::CascadeClassifier cascade;
  bool use_cascade = false;
  double verifier_threshold = 0.5;  // kVerifier: the option's or the model's
  bool banded_threshold = false;    // kVerifier: the model's thresholds per depth band
  // The verifier's threshold for a candidate whose centre lies at depth_m.
  double verifier_threshold_at(double depth_m) const {
    return banded_threshold ? options.verifier->threshold_at(depth_m) : verifier_threshold;
  }

  // The floor of this frame (the rig's or fitted, if the fit accepts one) and the slices with
  // its geometry tables: the precomputed ones for the rig floor, else a copy in *storage.
  const std::vector<HeadSlice>& frame_floor(const cv::Mat& disparity, const cv::Mat& valid,
                                            HeadLocatorResult& result,
                                            std::vector<HeadSlice>* storage) const;
  // Every slice searched (with the skin filter, and without it for depth_only_search), the
  // candidates sorted by score, at most kMaxCandidates.
  std::vector<SearchCandidate> search(const std::vector<HeadSlice>& slices, const GridImages& g,
                                      HeadLocatorResult& result) const;
  // The candidates after plain suppression (no verification), for evaluation.
  void list_candidates(const std::vector<SearchCandidate>& cands,
                       const std::vector<HeadSlice>& slices, HeadLocatorResult& result) const;
  // One candidate through measurement and the decision: the detection if it passes them, its
  // rejection counted (and listed) in result otherwise. It reads nothing of result, so candidates
  // can be verified side by side; centre_out gets the measured centre (pixels) that verify_all's
  // test against the accepted heads needs.
  std::optional<HeadDetection> verify(const SearchCandidate& c, const HeadSlice& slice,
                                      const MeasureInput& in, const GridImages& g,
                                      const cv::Mat& left_bgr, const cv::Mat& right_bgr,
                                      HeadLocatorResult& result, cv::Point2d* centre_out) const;
  // Every candidate in score order: suppressed by an accepted head, or verified, then (in order)
  // tested against the heads accepted before it (inside one) and confirmed by the Haar cascade.
  // With options.threads > 1, batches of candidates are verified side by side and their outcomes
  // taken in order, each as the one-thread loop takes it: the same heads, counts and rejected
  // list (a candidate a head of its own batch suppresses was measured for nothing).
  void verify_all(const std::vector<SearchCandidate>& cands, const std::vector<HeadSlice>& sl,
                  const MeasureInput& in, const GridImages& g, const cv::Mat& left_bgr,
                  const cv::Mat& right_bgr, HeadLocatorResult& result) const;
  bool haar_confirms(const cv::Mat& left_bgr, const cv::Rect& box) const;
};

const std::vector<HeadSlice>& HeadLocator::Impl::frame_floor(
    const cv::Mat& disparity, const cv::Mat& valid, HeadLocatorResult& result,
    std::vector<HeadSlice>* storage) const {
  const HeadLocatorOptions& o = options;
  if (rig.floor_plane) {
    result.floor_plane = rig.floor_plane;
  } else if (o.estimate_floor) {
    const FloorFit fit = fit_floor(rig, disparity, o.floor_fit, valid);
    result.floor_plane = fit.plane;
    result.floor_refused = fit.refused;
  }
  result.floor_known = result.floor_plane.has_value();
  if (!o.use_geometry || rig.floor_plane || !result.floor_plane) return slices;
  *storage = slices;
  build_geometry_tables(*storage, *result.floor_plane, cam, s, o);
  return *storage;
}

std::vector<SearchCandidate> HeadLocator::Impl::search(const std::vector<HeadSlice>& sl,
                                                       const GridImages& g,
                                                       HeadLocatorResult& result) const {
  const HeadLocatorOptions& o = options;
  const bool second_pass = o.depth_only_search && o.skin_filtered_shape;
  const int n_slices = static_cast<int>(sl.size());
  const int jobs = std::min(o.threads, n_slices);
  // With one job every slice appends to cands; with more, each slice's candidates and counts are
  // kept on their own and joined in slice order: the same list whichever job searched a slice.
  std::vector<SearchCandidate> cands;
  std::vector<std::vector<SearchCandidate>> found(jobs > 1 ? sl.size() : 0);
  std::vector<SliceSearchCounts> counts(sl.size());
  // Slices first, first + step, ... with one set of buffers.
  const auto search_slices = [&](int first, int step) {
    SliceSearchScratch scratch;
    for (int index = first; index < n_slices; index += step) {
      const size_t k = static_cast<size_t>(index);
      std::vector<SearchCandidate>* out = jobs > 1 ? &found[k] : &cands;
      SliceSearchCounts n = search_slice(sl[k], index, g.skin_depth, g.skin_integral, o, false, out,
                                         &g.skin_depth_rows, &scratch);
      if (second_pass) {
        const SliceSearchCounts d = search_slice(sl[k], index, g.depth, g.skin_integral, o, true,
                                                 out, &g.depth_rows, &scratch);
        n.searched = n.searched || d.searched;
        n.windows_scored += d.windows_scored;
      }
      counts[k] = n;
    }
  };
  if (jobs > 1) {
    // Interleaved slices per job: near and far slices differ in cost by 10x and more.
    cv::parallel_for_(
        cv::Range(0, jobs),
        [&](const cv::Range& r) {
          for (int j = r.start; j < r.end; ++j) search_slices(j, jobs);
        },
        jobs);
    for (const std::vector<SearchCandidate>& f : found)
      cands.insert(cands.end(), f.begin(), f.end());
  } else {
    search_slices(0, 1);
  }
  for (const SliceSearchCounts& n : counts) {
    result.windows_total += n.windows_total;
    result.windows_in_geometry += n.windows_in_geometry;
    result.windows_scored += n.windows_scored;
    result.slices_searched += n.searched ? 1 : 0;
  }
  // Best first; at equal score the skin-filtered candidate first (it saw the face).
  std::stable_sort(
      cands.begin(), cands.end(), [](const SearchCandidate& a, const SearchCandidate& b) {
        return a.score > b.score || (a.score == b.score && !a.depth_only && b.depth_only);
      });
  // A window both passes found (the grown skin covers all its slice pixels) is verified once.
  std::set<std::tuple<int, int, int>> seen;
  std::vector<SearchCandidate> unique;
  constexpr size_t kMaxCandidates = 400;
  for (const SearchCandidate& c : cands) {
    if (unique.size() >= kMaxCandidates) break;
    if (seen.insert({c.slice, c.x, c.y}).second) unique.push_back(c);
  }
  return unique;
}

void HeadLocator::Impl::list_candidates(const std::vector<SearchCandidate>& cands,
                                        const std::vector<HeadSlice>& sl,
                                        HeadLocatorResult& result) const {
  const cv::Rect frame({0, 0}, rig.image_size);
  for (const SearchCandidate& c : cands) {
    const cv::Rect box = candidate_box(c, sl[static_cast<size_t>(c.slice)], geo, s);
    const double z = sl[static_cast<size_t>(c.slice)].z;
    if (overlaps_kept(box, z, result.candidates, options)) continue;
    HeadDetection d;
    d.box = box & frame;
    d.score = c.score;
    d.slice = c.slice;
    d.depth_only = c.depth_only;
    const cv::Point2d pc = (box.tl() + box.br()) * 0.5;
    d.center_left = cv::Vec3d((pc.x - cam.cx) * z / cam.f, (pc.y - cam.cy) * z / cam.f, z);
    result.candidates.push_back(d);
  }
}

bool HeadLocator::Impl::haar_confirms(const cv::Mat& left_bgr, const cv::Rect& box) const {
  const cv::Rect roi = cv::Rect(box.x - box.width / 4, box.y - box.height / 6, box.width * 3 / 2,
                                box.height * 4 / 3) &
                       cv::Rect({0, 0}, left_bgr.size());
  cv::Mat grey;
  if (left_bgr.channels() == 3) {
    cv::cvtColor(left_bgr(roi), grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = left_bgr(roi).clone();
  }
  // The cascade's smallest face is 24 px: enlarge small heads.
  const double scale = std::max(1.0, 72.0 / std::max(1, roi.width));
  if (scale > 1.0) cv::resize(grey, grey, cv::Size(), scale, scale, cv::INTER_LINEAR);
  std::vector<cv::Rect> faces;
  std::lock_guard<std::mutex> lock(cascade_mutex);
  cascade.detectMultiScale(
      grey, faces, 1.1, 3, 0,
      cv::Size(static_cast<int>(0.35 * grey.cols), static_cast<int>(0.35 * grey.cols)));
  return !faces.empty();
}

std::optional<HeadDetection> HeadLocator::Impl::verify(const SearchCandidate& c,
                                                       const HeadSlice& sl, const MeasureInput& in,
                                                       const GridImages& g, const cv::Mat& left_bgr,
                                                       const cv::Mat& right_bgr,
                                                       HeadLocatorResult& result,
                                                       cv::Point2d* centre_out) const {
  const HeadLocatorOptions& o = options;
  const cv::Rect frame({0, 0}, rig.image_size);
  const cv::Rect box = candidate_box(c, sl, geo, s);
  std::optional<HeadMeasurements> m = measure_head_first(in, box, sl);
  if (!m) {
    ++result.rejections.no_depth;
    return std::nullopt;
  }
  *centre_out = m->centre;
  // With the verifier deciding and nothing but the verdict leaving verify (keep_rejected would
  // report the measurements), a candidate that no value of the remaining measurements could make
  // a head is rejected before they are taken (HeadLocatorOptions::skip_futile_measurements).
  const bool defer = o.verify && o.decision == HeadDecision::kVerifier &&
                     o.skip_futile_measurements && !o.keep_rejected;
  if (!defer) measure_head_rest(in, *m);
  HeadDetection det;
  det.score = c.score;
  det.slice = c.slice;
  det.depth_only = c.depth_only;
  det.center_left = head_centre_left(*m, cam, o);
  const double z_centre = det.center_left[2];
  const double threshold = verifier_threshold_at(z_centre);
  det.box = cv::Rect(static_cast<int>(std::lround(m->centre.x - m->rx)),
                     static_cast<int>(std::lround(m->centre.y - m->ry)), box.width, box.height) &
            frame;
  // C and P at the candidate window (grid values).
  int n = 0;
  const double sk = box_sum(g.skin_integral, c.x, c.y, c.x + sl.w, c.y + sl.h, &n);
  det.skin_share = n > 0 ? sk / n : 0.0;
  det.correlation = o.t > 0 ? (c.score - (1 - o.t) * det.skin_share) / o.t : 0.0;
  if (in.floor) {
    const cv::Vec4d& pl = *in.floor;
    det.height_m = pl[0] * det.center_left[0] + pl[1] * det.center_left[1] +
                   pl[2] * det.center_left[2] + pl[3];
  }
  const auto take_rest = [&] {
    det.relief_m = det.relief_block_m = m->relief_m;
    det.relief_t = det.relief_block_t = m->relief_t;
    det.relief_fitted = m->relief_fitted;
    det.level_share = m->level_share;
    det.shape_dz = m->shape_dz;
    det.shape_measured = m->shape_measured;
  };
  take_rest();
  det.depth_spread_m = m->spread_m;
  // Of the ellipse's visible part (a head cut by the border is not less measured for it).
  det.measured_fill =
      m->count / std::max(1e-9, M_PI * m->rx * m->ry *
                                    (m->visible_share < 1 ? std::max(m->visible_share, 0.5) : 1.0));
  det.width_ratio = m->width_ratio;
  det.side_fill = m->side_fill;
  det.above_fill = m->above_fill;
  det.below_fill = m->below_fill;
  const auto rejected = [&](Rejection why) {
    count_rejection(result.rejections, why);
    if (o.keep_rejected || why == Rejection::kMeasured) {
      det.rejected_by = rejection_name(why);
      result.rejected.push_back(det);
    }
    return std::nullopt;
  };
  // The photometric relief (the costliest measurement).
  const auto photometric = [&] {
    if (!m->relief_fitted || !o.photometric_relief || right_bgr.empty()) return;
    const SurfaceFit sf = fit_disparity_surface(left_bgr, right_bgr, m->fit_pixels, m->centre,
                                                m->rx, m->ry, m->coef, o.surface_fit);
    if (!sf.ok) return;
    det.relief_m = -sf.coef[3] * m->z_surface * m->z_surface / cam.fb;
    det.relief_t = -sf.coef[3] / sf.k_se;
    det.relief_se_m = sf.k_se * m->z_surface * m->z_surface / cam.fb;
    det.relief_photometric = true;
  };
  if (o.verify && o.decision == HeadDecision::kHandCuts) {
    Rejection why = decide_shape(det, in.floor.has_value(), o);
    if (why != Rejection::kNone) return rejected(why);
    photometric();  // last: only for candidates that passed the cheaper tests
    why = decide_relief(det, m->relief_fitted, m->spread_m, o);
    if (why != Rejection::kNone) return rejected(why);
  } else if (o.verify) {
    if (defer) {
      if (o.verifier->max_probability_over_deferred(head_verifier_features(det)) < threshold) {
        ++result.rest_skipped;
        return rejected(Rejection::kVerifier);
      }
      measure_head_rest(in, *m);
      take_rest();
      // ... and one that no outcome of the photometric fit could lift to the threshold is
      // rejected without it.
      if (o.photometric_relief &&
          o.verifier->max_probability_over_photometric(head_verifier_features(det)) < threshold) {
        ++result.photometric_skipped;
        return rejected(Rejection::kVerifier);
      }
    }
    photometric();
    if (o.decision == HeadDecision::kMeasureOnly) return rejected(Rejection::kMeasured);
    det.probability = o.verifier->probability(det);
    if (det.probability < threshold) return rejected(Rejection::kVerifier);
  }
  return det;
}

void HeadLocator::Impl::verify_all(const std::vector<SearchCandidate>& cands,
                                   const std::vector<HeadSlice>& sl, const MeasureInput& in,
                                   const GridImages& g, const cv::Mat& left_bgr,
                                   const cv::Mat& right_bgr, HeadLocatorResult& result) const {
  const HeadLocatorOptions& o = options;
  const auto suppressed = [&](const SearchCandidate& c) {
    // Only accepted heads suppress: a rejected candidate does not hide a good neighbour.
    const HeadSlice& slice = sl[static_cast<size_t>(c.slice)];
    return overlaps_kept(candidate_box(c, slice, geo, s), slice.z, result.heads, o);
  };
  // In score order: a verified head inside an accepted one is rejected (verification on), the
  // cascade confirms the rest, and they are accepted.
  const auto take = [&](std::optional<HeadDetection>& det, const cv::Point2d& centre) {
    if (!det) return;
    if (o.verify && inside_an_accepted_head(centre, det->center_left[2], result.heads)) {
      count_rejection(result.rejections, Rejection::kInside);
      if (o.keep_rejected) {
        det->rejected_by = rejection_name(Rejection::kInside);
        result.rejected.push_back(*det);
      }
      return;
    }
    if (use_cascade) {
      det->haar_confirmed = haar_confirms(left_bgr, det->box);
      if (!det->haar_confirmed) {
        ++result.rejections.haar;
        return;
      }
    }
    result.heads.push_back(*det);
  };
  if (o.threads <= 1) {
    for (const SearchCandidate& c : cands) {
      if (suppressed(c)) continue;
      cv::Point2d centre;
      std::optional<HeadDetection> det =
          verify(c, sl[static_cast<size_t>(c.slice)], in, g, left_bgr, right_bgr, result, &centre);
      take(det, centre);
    }
    return;
  }
  struct Outcome {
    bool verified = false;
    HeadLocatorResult local;  // its counts and rejected list
    std::optional<HeadDetection> det;
    cv::Point2d centre;
  };
  const size_t batch = 4 * static_cast<size_t>(o.threads);
  std::vector<Outcome> out;
  for (size_t first = 0; first < cands.size(); first += batch) {
    const size_t n = std::min(batch, cands.size() - first);
    out.assign(n, Outcome{});
    // Measured side by side against the heads accepted before the batch (read only).
    cv::parallel_for_(
        cv::Range(0, static_cast<int>(n)),
        [&](const cv::Range& r) {
          for (int j = r.start; j < r.end; ++j) {
            const SearchCandidate& c = cands[first + static_cast<size_t>(j)];
            Outcome& x = out[static_cast<size_t>(j)];
            if (suppressed(c)) continue;  // the heads only grow: suppressed in order too
            x.verified = true;
            x.det = verify(c, sl[static_cast<size_t>(c.slice)], in, g, left_bgr, right_bgr, x.local,
                           &x.centre);
          }
        },
        static_cast<double>(n));
    // Taken in order, as the one-thread loop takes them.
    for (size_t j = 0; j < n; ++j) {
      Outcome& x = out[j];
      if (!x.verified || suppressed(cands[first + j])) continue;
      add_rejection_counts(result.rejections, x.local.rejections);
      result.rest_skipped += x.local.rest_skipped;
      result.photometric_skipped += x.local.photometric_skipped;
      result.rejected.insert(result.rejected.end(), x.local.rejected.begin(),
                             x.local.rejected.end());
      take(x.det, x.centre);
    }
  }
}

HeadLocator::HeadLocator(const Rig& rig, const HeadLocatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.validate();
  rig.validate();
  Impl& m = *impl_;
  m.rig = rig;
  m.options = options;
  m.cam = LocatorCamera::of(rig);
  m.s = options.search_subsample;
  m.grid = cv::Size(rig.image_size.width / m.s, rig.image_size.height / m.s);
  m.geo = silhouette_geometry(options);
  m.slices = build_slices(m.cam, m.grid, m.s, options);
  for (const HeadSlice& sl : m.slices) m.positions += sl.positions();
  m.admitted = m.positions;
  if (rig.floor_plane && options.use_geometry) {
    m.admitted = build_geometry_tables(m.slices, *rig.floor_plane, m.cam, m.s, options);
  }
  if (options.decision == HeadDecision::kVerifier) {
    m.verifier_threshold =
        options.verifier_threshold >= 0 ? options.verifier_threshold : options.verifier->threshold;
    m.banded_threshold = options.verifier_threshold < 0 && options.verifier->banded();
  }
  if (!options.haar_cascade.empty()) {
    if (!m.cascade.load(options.haar_cascade.string())) {
      throw FileError(options.haar_cascade, "cannot load the Haar cascade (OpenCV XML expected)");
    }
    m.use_cascade = true;
  }
}

HeadLocator::~HeadLocator() = default;
HeadLocator::HeadLocator(HeadLocator&&) noexcept = default;
HeadLocator& HeadLocator::operator=(HeadLocator&&) noexcept = default;
const HeadLocatorOptions& HeadLocator::options() const { return impl_->options; }
const Rig& HeadLocator::rig() const { return impl_->rig; }
double HeadLocator::geometry_admitted_share() const {
  return impl_->positions > 0 ? static_cast<double>(impl_->admitted) / impl_->positions : 1.0;
}

namespace {

void check_inputs(const Rig& rig, const cv::Mat& left_bgr, const cv::Mat& disparity,
                  const cv::Mat& skin, const cv::Mat& right_bgr, const cv::Mat& valid) {
  require_image_size(rig, left_bgr.size(), "the left image");
  require_image_size(rig, disparity.size(), "the disparity");
  require_image_size(rig, skin.size(), "the skin mask");
  if (disparity.type() != CV_32FC1) {
    throw Error("the disparity is " + describe(disparity) + ", expected float32 (CV_32FC1)");
  }
  if (skin.type() != CV_8UC1) {
    throw Error("the skin mask is " + describe(skin) + ", expected 8-bit single channel");
  }
  if (left_bgr.type() != CV_8UC3 && left_bgr.type() != CV_8UC1) {
    throw Error("the left image is " + describe(left_bgr) + ", expected 8-bit BGR or grey");
  }
  if (!right_bgr.empty() &&
      (right_bgr.size() != left_bgr.size() || right_bgr.type() != left_bgr.type())) {
    throw Error("the right image is " + describe(right_bgr) + ", the left " + describe(left_bgr) +
                ": expected the same size and type");
  }
  if (!valid.empty() && (valid.size() != disparity.size() || valid.type() != CV_8UC1)) {
    throw Error("the validity mask is " + describe(valid) + ", the disparity " +
                describe(disparity) + ": expected 8-bit single channel of the same size");
  }
}

}  // namespace

HeadLocatorResult HeadLocator::locate(const cv::Mat& left_bgr, const cv::Mat& disparity,
                                      const cv::Mat& skin, const cv::Mat& right_bgr,
                                      const cv::Mat& valid) const {
  const Impl& m = *impl_;
  const HeadLocatorOptions& o = m.options;
  Stopwatch total, watch;
  HeadLocatorResult result;
  check_inputs(m.rig, left_bgr, disparity, skin, right_bgr, valid);
  std::vector<HeadSlice> frame_slices;
  const std::vector<HeadSlice>& slices = m.frame_floor(disparity, valid, result, &frame_slices);
  const GridImages grid = make_grid_images(disparity, skin, m.s, o);
  // Verification reads measured pixels only: interpolated ones are marked invalid.
  cv::Mat measured = disparity;
  if (!valid.empty()) measured_disparity(disparity, valid, measured);  // head_kernels.h
  result.timing.prepare_ms = watch.elapsed_ms();
  watch.restart();

  const std::vector<SearchCandidate> cands = m.search(slices, grid, result);
  result.timing.search_ms = watch.elapsed_ms();
  watch.restart();

  m.list_candidates(cands, slices, result);
  const MeasureInput in{measured, m.cam, o, result.floor_plane};
  m.verify_all(cands, slices, in, grid, left_bgr, right_bgr, result);
  if (o.verify && result.floor_plane && o.same_person_radius_m > 0) {
    const std::vector<HeadDetection> dropped =
        drop_lower_heads_of_same_person(result.heads, *result.floor_plane, o);
    result.rejections.below += static_cast<int>(dropped.size());
    if (o.keep_rejected) {
      result.rejected.insert(result.rejected.end(), dropped.begin(), dropped.end());
    }
  }
  result.timing.verify_ms = watch.elapsed_ms();
  result.timing.total_ms = total.elapsed_ms();
  return result;
}

}  // namespace headloc
