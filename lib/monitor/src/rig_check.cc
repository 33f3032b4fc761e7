#include "headloc/monitor/rig_check.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <ostream>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

constexpr double kMinDx = -2.0;       // px: the band's near edge (rectification and corner noise)
constexpr double kMinSigmaPx = 0.5;   // px: FAST corners sit on whole pixels, so a MAD of 0 is
                                      // quantisation, not a perfect fit
constexpr int kFitRounds = 3;
constexpr int kDescriptorBytes = 32;  // ORB

cv::Mat to_grey(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return grey;
}

int hamming(const std::uint8_t* a, const std::uint8_t* b) {
  int bits = 0;
  for (int i = 0; i < kDescriptorBytes; i += 8) {
    std::uint64_t x, y;
    std::memcpy(&x, a + i, 8);
    std::memcpy(&y, b + i, 8);
    bits += std::popcount(x ^ y);
  }
  return bits;
}

struct Features {
  std::vector<cv::Point2f> rectified;  // keypoint positions in rectified pixels
  cv::Mat descriptors;                 // CV_8U, one 32-byte row per keypoint
};

Features detect(const cv::Ptr<cv::ORB>& orb, const cv::Mat& image, const cv::Matx33d& K,
                const cv::Mat& D, const cv::Matx33d& R, const cv::Matx34d& P) {
  Features f;
  std::vector<cv::KeyPoint> keypoints;
  orb->detectAndCompute(to_grey(image), cv::noArray(), keypoints, f.descriptors);
  if (keypoints.empty()) return f;
  std::vector<cv::Point2f> raw;
  raw.reserve(keypoints.size());
  for (const cv::KeyPoint& k : keypoints) raw.push_back(k.pt);
  cv::undistortPoints(raw, f.rectified, cv::Mat(K), D, cv::Mat(R), cv::Mat(P));
  return f;
}

struct Match {
  cv::Point2d left, right;
};

// Each left keypoint against the right keypoints in its epipolar band, ratio test.
std::vector<Match> match_in_band(const Features& l, const Features& r,
                                 const RigCheckOptions& o) {
  std::vector<Match> out;
  if (l.rectified.empty() || r.rectified.empty()) return out;
  std::vector<int> order(r.rectified.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return r.rectified[a].y < r.rectified[b].y; });
  std::vector<double> ys(order.size());
  for (std::size_t i = 0; i < order.size(); ++i) ys[i] = r.rectified[order[i]].y;
  for (std::size_t i = 0; i < l.rectified.size(); ++i) {
    const cv::Point2f p = l.rectified[i];
    const auto lo = std::lower_bound(ys.begin(), ys.end(), static_cast<double>(p.y) - o.search_dy_px);
    const auto hi = std::upper_bound(ys.begin(), ys.end(), static_cast<double>(p.y) + o.search_dy_px);
    int best = -1, best_d = 1 << 20, second_d = 1 << 20;
    for (auto it = lo; it != hi; ++it) {
      const int j = order[static_cast<std::size_t>(it - ys.begin())];
      const double dx = static_cast<double>(p.x) - static_cast<double>(r.rectified[j].x);
      if (dx < kMinDx || dx > o.max_disparity_px) continue;
      const int d = hamming(l.descriptors.ptr(static_cast<int>(i)), r.descriptors.ptr(j));
      if (d < best_d) {
        second_d = best_d;
        best_d = d;
        best = j;
      } else if (d < second_d) {
        second_d = d;
      }
    }
    if (best < 0 || best_d > o.max_descriptor_distance) continue;
    if (second_d < (1 << 20) && best_d >= o.ratio * second_d) continue;
    out.push_back({p, r.rectified[best]});
  }
  return out;
}

struct VerticalFit {
  double a = 0, b = 0, c = 0;
  int inliers = 0;
};

// dy = a + b x + c y (x, y centred on the principal point), robust: median start, then least
// squares on the residuals within 3 sigma (sigma = 1.4826 MAD, at least kMinSigmaPx).
VerticalFit fit_vertical(const std::vector<Match>& m, cv::Point2d centre) {
  VerticalFit fit;
  std::vector<double> dy(m.size());
  for (std::size_t i = 0; i < m.size(); ++i) dy[i] = m[i].right.y - m[i].left.y;
  fit.a = median(dy);
  std::vector<double> residual(m.size());
  for (int round = 0; round < kFitRounds; ++round) {
    for (std::size_t i = 0; i < m.size(); ++i)
      residual[i] = std::abs(dy[i] - (fit.a + fit.b * (m[i].left.x - centre.x) +
                                      fit.c * (m[i].left.y - centre.y)));
    const double sigma = std::max(kMinSigmaPx, 1.4826 * median(residual));
    cv::Matx33d ata = cv::Matx33d::zeros();
    cv::Vec3d atb(0, 0, 0);
    int n = 0;
    for (std::size_t i = 0; i < m.size(); ++i) {
      if (residual[i] > 3 * sigma) continue;
      const cv::Vec3d row(1, m[i].left.x - centre.x, m[i].left.y - centre.y);
      ata += row * row.t();
      atb += dy[i] * row;
      ++n;
    }
    fit.inliers = n;
    cv::Vec3d x;
    if (n < 6 || !cv::solve(ata, atb, x, cv::DECOMP_CHOLESKY)) break;
    fit.a = x[0];
    fit.b = x[1];
    fit.c = x[2];
  }
  return fit;
}

}  // namespace

void RigCheckOptions::validate() const {
  require_option(feature_every >= 1 && feature_every <= 30, "rig_check.feature_every",
                 std::to_string(feature_every), "1 to 30 frames");
  require_option(max_features >= 20 && max_features <= 5000, "rig_check.max_features",
                 std::to_string(max_features), "20 to 5000");
  require_option(fast_threshold >= 1 && fast_threshold <= 255, "rig_check.fast_threshold",
                 std::to_string(fast_threshold), "1 to 255 grey levels");
  require_option(ratio > 0 && ratio <= 1, "rig_check.ratio", fixed(ratio, 3), "a ratio in (0, 1]");
  require_option(max_descriptor_distance >= 1 && max_descriptor_distance <= 256,
                 "rig_check.max_descriptor_distance", std::to_string(max_descriptor_distance),
                 "1 to 256 bits");
  require_option(max_disparity_px > 0 && std::isfinite(max_disparity_px),
                 "rig_check.max_disparity_px", fixed(max_disparity_px, 2), "a positive number of px");
  require_option(search_dy_px > 0 && search_dy_px <= 200, "rig_check.search_dy_px",
                 fixed(search_dy_px, 2), "(0, 200] px");
  require_option(min_matches >= 6 && min_matches <= 5000, "rig_check.min_matches",
                 std::to_string(min_matches), "6 to 5000");
  require_option(max_vertical_px > 0 && std::isfinite(max_vertical_px),
                 "rig_check.max_vertical_px", fixed(max_vertical_px, 3), "a positive number of px");
  require_option(max_offset_px > 0 && std::isfinite(max_offset_px), "rig_check.max_offset_px",
                 fixed(max_offset_px, 3), "a positive number of px");
  require_option(offset_window_px > max_offset_px && std::isfinite(offset_window_px),
                 "rig_check.offset_window_px", fixed(offset_window_px, 3),
                 "more than rig_check.max_offset_px");
  require_option(mode_half_width_px > 0 && mode_half_width_px < offset_window_px,
                 "rig_check.mode_half_width_px", fixed(mode_half_width_px, 3),
                 "(0, rig_check.offset_window_px) px");
  require_option(min_support > 0 && min_support <= 1, "rig_check.min_support",
                 fixed(min_support, 3), "a share in (0, 1]");
  require_option(min_background_points >= 1, "rig_check.min_background_points",
                 std::to_string(min_background_points), "at least 1");
  require_option(raise_n >= 1 && raise_n <= 30, "rig_check.raise_n", std::to_string(raise_n),
                 "1 to 30 frames (the fault must rise within 1 s at 30 fps)");
  require_option(raise_k >= 1 && raise_k <= raise_n, "rig_check.raise_k", std::to_string(raise_k),
                 "1 to rig_check.raise_n (" + std::to_string(raise_n) + ")");
  require_option(clear_frames >= 1 && clear_frames <= 10000, "rig_check.clear_frames",
                 std::to_string(clear_frames), "1 to 10000 frames");
}

std::ostream& operator<<(std::ostream& os, const RigCheckResult& r) {
  os << "{matches " << r.matches << ", inliers " << r.inliers << ", vertical "
     << (r.vertical_px ? fixed(*r.vertical_px, 2) : "-") << " px (offset "
     << fixed(r.dy_offset_px, 2) << ", slope " << fixed(r.dy_slope, 5) << "), background "
     << r.background_points << " points, offset " << (r.offset_px ? fixed(*r.offset_px, 2) : "-")
     << " px, support " << percent(r.support) << (r.suspect ? ", suspect" : "")
     << (r.raised ? ", raised" : "") << "}";
  return os;
}

RigCheck::RigCheck(const Rig& rig, RigCheckOptions options) : rig_(rig), options_(options) {
  options_.validate();
}

void RigCheck::feature_evidence(const cv::Mat& left, const cv::Mat& right,
                                RigCheckResult& result) const {
  result.features_run = true;
  if (left.empty() || right.empty() || left.depth() != CV_8U || right.depth() != CV_8U) return;
  // One pyramid level: a bump of a few degrees does not change the scale, and level-0 corners are
  // the most precise. The detector is cheap to make; keeping none keeps RigCheck copyable.
  const cv::Ptr<cv::ORB> orb = cv::ORB::create(options_.max_features, 1.2f, 1, 31, 0, 2,
                                               cv::ORB::FAST_SCORE, 31, options_.fast_threshold);
  const Features l = detect(orb, left, rig_.K1, rig_.D1, rig_.R1, rig_.P1);
  const Features r = detect(orb, right, rig_.K2, rig_.D2, rig_.R2, rig_.P2);
  const std::vector<Match> matches = match_in_band(l, r, options_);
  result.matches = static_cast<int>(matches.size());
  if (result.matches < options_.min_matches) return;
  std::vector<double> abs_dy(matches.size());
  for (std::size_t i = 0; i < matches.size(); ++i)
    abs_dy[i] = std::abs(matches[i].right.y - matches[i].left.y);
  result.median_abs_dy_px = median(abs_dy);
  const VerticalFit fit = fit_vertical(matches, rig_.principal_point());
  result.inliers = fit.inliers;
  if (fit.inliers < options_.min_matches) return;
  result.dy_offset_px = fit.a;
  result.dy_slope = fit.b;
  result.vertical_px = std::abs(fit.a) + std::abs(fit.b) * rig_.image_size.width / 2.0 +
                       std::abs(fit.c) * rig_.image_size.height / 2.0;
}

void RigCheck::background_evidence(const cv::Mat& disparity, const BackgroundModel& background,
                                   RigCheckResult& result) const {
  if (disparity.empty() || disparity.type() != CV_32F || disparity.size() != background.image_size)
    return;
  const double w = options_.offset_window_px, half = options_.mode_half_width_px;
  // Histogram of live - background on bins of half / 2, then the window of +-half with the most
  // points: the static cell.
  const double bin = half / 2;
  const int bins = static_cast<int>(std::ceil(2 * w / bin));
  std::vector<int> hist(static_cast<std::size_t>(bins), 0);
  std::vector<double> diffs;
  diffs.reserve(static_cast<std::size_t>(background.disparity.total()));
  int compared = 0;
  const int s = background.stride;
  for (int r = 0; r < background.disparity.rows; ++r) {
    const float* bg = background.disparity.ptr<float>(r);
    const float* d = disparity.ptr<float>(r * s);
    for (int c = 0; c < background.disparity.cols; ++c) {
      const float live = d[c * s];
      if (!std::isfinite(bg[c]) || !std::isfinite(live) || live <= 0) continue;
      ++compared;
      const double diff = static_cast<double>(live) - static_cast<double>(bg[c]);
      if (std::abs(diff) >= w) continue;
      diffs.push_back(diff);
      hist[static_cast<std::size_t>(std::clamp(static_cast<int>((diff + w) / bin), 0, bins - 1))]++;
    }
  }
  result.background_points = compared;
  if (compared < options_.min_background_points) return;
  int best = 0, best_count = -1;
  for (int i = 0; i < bins; ++i) {
    int count = 0;
    for (int j = std::max(0, i - 2); j <= std::min(bins - 1, i + 2); ++j) count += hist[j];
    if (count > best_count) {
      best_count = count;
      best = i;
    }
  }
  const double centre = -w + (best + 0.5) * bin;
  double sum = 0;
  int n = 0;
  for (const double diff : diffs)
    if (std::abs(diff - centre) <= half) {
      sum += diff;
      ++n;
    }
  result.support = static_cast<double>(n) / compared;
  if (n == 0 || result.support < options_.min_support) return;
  result.offset_px = sum / n;
}

std::optional<Fault> RigCheck::update(const cv::Mat& left, const cv::Mat& right,
                                      const cv::Mat& disparity,
                                      const BackgroundModel* background) {
  if (!options_.enabled) return std::nullopt;
  Stopwatch watch;
  RigCheckResult r;
  if (frames_++ % static_cast<std::uint64_t>(options_.feature_every) == 0) {
    feature_evidence(left, right, r);
    if (r.vertical_px)
      last_feature_suspect_ = *r.vertical_px > options_.max_vertical_px;
    else
      last_feature_suspect_.reset();
  }
  if (background) background_evidence(disparity, *background, r);
  const bool background_suspect = r.offset_px && std::abs(*r.offset_px) > options_.max_offset_px;
  const bool feature_suspect = last_feature_suspect_.value_or(false);
  r.suspect = feature_suspect || background_suspect;
  const bool verdict = last_feature_suspect_.has_value() || r.offset_px.has_value();
  window_.push_back(r.suspect ? 1 : 0);
  while (static_cast<int>(window_.size()) > options_.raise_n) window_.pop_front();
  const int suspects = static_cast<int>(std::count(window_.begin(), window_.end(), 1));
  if (!raised_ && suspects >= options_.raise_k) {
    raised_ = true;
    clean_run_ = 0;
    evidence_ = r;
  } else if (raised_) {
    clean_run_ = r.suspect ? 0 : (verdict ? clean_run_ + 1 : clean_run_);
    if (clean_run_ >= options_.clear_frames) {
      raised_ = false;
      window_.clear();
    }
  }
  if (raised_ && r.suspect) evidence_ = r;
  r.raised = raised_;
  r.time_ms = watch.elapsed_ms();
  last_ = r;
  if (!raised_) return std::nullopt;
  return Fault{FaultCode::kRigMoved, detail()};
}

std::string RigCheck::detail() const {
  std::string s = "the rig no longer matches its calibration:";
  const RigCheckResult& e = evidence_;
  if (e.vertical_px)
    s += " vertical misalignment " + fixed(*e.vertical_px, 2) + " px (limit " +
         fixed(options_.max_vertical_px, 2) + ", offset " + fixed(e.dy_offset_px, 2) +
         " px, roll " + fixed(std::atan(e.dy_slope) * 180 / M_PI, 2) + " deg, " +
         std::to_string(e.inliers) + " matches);";
  if (e.offset_px)
    s += " static cell " + fixed(*e.offset_px, 2) + " px off the background disparity (limit " +
         fixed(options_.max_offset_px, 2) + ", " + percent(e.support) + " of " +
         std::to_string(e.background_points) + " points);";
  if (!raised_ || clean_run_ == 0)
    s += " recalibrate or restore the camera mount";
  else
    s += " clean for " + std::to_string(clean_run_) + " of " +
         std::to_string(options_.clear_frames) + " frames";
  return s;
}

}  // namespace headloc
