#include "headloc/testing/head_truth.h"

#include <algorithm>
#include <cassert>
#include <tuple>

namespace headloc {

HeadMatchResult& HeadMatchResult::operator+=(const HeadMatchResult& o) {
  truth_heads += o.truth_heads;
  found += o.found;
  false_heads += o.false_heads;
  poster_hits += o.poster_hits;
  posters_visible += o.posters_visible;
  center_errors_m.insert(center_errors_m.end(), o.center_errors_m.begin(), o.center_errors_m.end());
  return *this;
}

HeadMatchResult match_heads(const SyntheticScene& scene, const std::vector<cv::Vec3d>& centers,
                            const std::vector<cv::Rect>& boxes, const HeadMatchOptions& options) {
  assert(centers.size() == boxes.size());
  HeadMatchResult r;
  r.truth_of_detection.assign(centers.size(), -1);
  std::vector<std::tuple<double, size_t, size_t>> pairs;  // distance, detection, truth
  for (size_t d = 0; d < centers.size(); ++d) {
    for (size_t t = 0; t < scene.heads.size(); ++t) {
      const double e = cv::norm(centers[d] - scene.heads[t].center_left);
      if (e <= options.max_center_error_m) pairs.emplace_back(e, d, t);
    }
  }
  std::sort(pairs.begin(), pairs.end());
  std::vector<bool> truth_used(scene.heads.size(), false), det_used(centers.size(), false);
  for (const auto& [e, d, t] : pairs) {
    if (truth_used[t] || det_used[d]) continue;
    truth_used[t] = det_used[d] = true;
    r.truth_of_detection[d] = static_cast<int>(t);
  }
  const auto required = [&](const SyntheticHead& h) {
    return h.in_image && h.visible_fraction >= options.min_visible_fraction;
  };
  for (size_t t = 0; t < scene.heads.size(); ++t) {
    if (!required(scene.heads[t])) continue;
    ++r.truth_heads;
    if (truth_used[t]) {
      ++r.found;
      for (size_t d = 0; d < centers.size(); ++d) {
        if (r.truth_of_detection[d] == static_cast<int>(t)) {
          r.center_errors_m.push_back(cv::norm(centers[d] - scene.heads[t].center_left));
        }
      }
    }
  }
  for (size_t d = 0; d < centers.size(); ++d) {
    if (det_used[d]) continue;
    ++r.false_heads;
    const cv::Point c = (boxes[d].tl() + boxes[d].br()) / 2;
    if (c.x >= 0 && c.y >= 0 && c.x < scene.labels.cols && c.y < scene.labels.rows &&
        label_kind(scene.labels.at<std::uint16_t>(c)) == SyntheticLabel::kPoster) {
      ++r.poster_hits;
    }
  }
  for (const SyntheticPosterTruth& p : scene.posters) r.posters_visible += p.visible_pixels >= 50;
  return r;
}

}  // namespace headloc
