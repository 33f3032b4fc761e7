#include "headloc/monitor/rig_check.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <ostream>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/bits.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

constexpr double kMinSigmaPx = 0.5;  // px: FAST corners sit on whole pixels, so a MAD of 0 is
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
    bits += popcount64(x ^ y);  // headloc/core/bits.h: no libgcc call
  }
  return bits;
}

struct Features {
  std::vector<cv::Point2f> rectified;  // keypoint positions in rectified pixels
  cv::Mat descriptors;                 // CV_8U, one 32-byte row per keypoint
};

// ORB (one pyramid level) with FAST at `threshold`, or first at the higher `start` when that
// finds max_features corners: FAST's score of a corner does not depend on the threshold, a corner
// at a threshold is one whose score reaches it, and non-maximum suppression only drops a corner
// for a neighbour of at least its score. So the corners of score >= start come out the same at
// either threshold, and when there are max_features of them ORB keeps the same best ones (with
// their ties) at both; only fewer candidates are scored. In a different order, which the caller
// makes canonical. retried: start found too few and `threshold` ran too.
// Runs detect_at(t) (returning how many corners it kept) at the higher `start` first and again at
// `threshold` when that kept fewer than max_features; returns whether it ran again.
template <typename DetectAt>
bool detect_adaptive(int max_features, int threshold, int start, const DetectAt& detect_at) {
  const int first = std::max(threshold, start);
  if (detect_at(first) >= max_features || first == threshold) return false;
  detect_at(threshold);
  return true;
}

void detect_orb(const cv::Mat& grey, int max_features, int threshold, int start,
                std::vector<cv::KeyPoint>& keypoints, cv::Mat& descriptors, bool& retried) {
  retried = detect_adaptive(max_features, threshold, start, [&](int t) {
    // The detector is cheap to make; keeping none keeps RigCheck copyable.
    const cv::Ptr<cv::ORB> orb =
        cv::ORB::create(max_features, 1.2f, 1, 31, 0, 2, cv::ORB::FAST_SCORE, 31, t);
    orb->detectAndCompute(grey, cv::noArray(), keypoints, descriptors);
    return static_cast<int>(keypoints.size());
  });
}

// The lowest score ORB kept when it kept max_features (the next frame's start is below it), else
// the threshold itself.
int boundary_score(const std::vector<cv::KeyPoint>& keypoints, int max_features, int threshold) {
  if (static_cast<int>(keypoints.size()) < max_features) return threshold;
  float lowest = std::numeric_limits<float>::infinity();
  for (const cv::KeyPoint& k : keypoints) lowest = std::min(lowest, k.response);
  return std::max(threshold, static_cast<int>(std::floor(lowest)));
}

// The FAST corners at `threshold`, or first at the higher `start` (detect_orb's argument holds for
// fast_corners too: the same corners, fewer scored).
void detect_upright(const cv::Mat& grey, int max_features, int threshold, int start,
                    std::vector<cv::KeyPoint>& keypoints, cv::Mat& descriptors, bool& retried) {
  retried = detect_adaptive(max_features, threshold, start, [&](int t) {
    rig_detail::fast_corners(grey, max_features, t, keypoints);
    return static_cast<int>(keypoints.size());
  });
  descriptors.release();
  if (keypoints.empty()) return;
  cv::Mat blurred;
  rig_detail::descriptor_blur(grey, blurred);
  rig_detail::upright_descriptors(blurred, keypoints, descriptors);
}

Features detect(const cv::Mat& image, const RigCheckOptions& o, int start, const cv::Matx33d& K,
                const cv::Mat& D, const cv::Matx33d& R, const cv::Matx34d& P, int& boundary,
                int& retries) {
  Features f;
  std::vector<cv::KeyPoint> keypoints;
  bool retried = false;
  if (o.upright_descriptors)
    detect_upright(to_grey(image), o.max_features, o.fast_threshold, start, keypoints,
                   f.descriptors, retried);
  else
    detect_orb(to_grey(image), o.max_features, o.fast_threshold, start, keypoints, f.descriptors,
               retried);
  retries += retried ? 1 : 0;
  boundary = boundary_score(keypoints, o.max_features, o.fast_threshold);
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
std::vector<Match> match_in_band(const Features& l, const Features& r, const RigCheckOptions& o) {
  std::vector<Match> out;
  if (l.rectified.empty() || r.rectified.empty()) return out;
  std::vector<int> order(r.rectified.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return r.rectified[a].y < r.rectified[b].y; });
  std::vector<double> ys(order.size());
  for (std::size_t i = 0; i < order.size(); ++i)
    ys[i] = static_cast<double>(r.rectified[order[i]].y);
  for (std::size_t i = 0; i < l.rectified.size(); ++i) {
    const cv::Point2f p = l.rectified[i];
    const auto lo =
        std::lower_bound(ys.begin(), ys.end(), static_cast<double>(p.y) - o.search_dy_px);
    const auto hi =
        std::upper_bound(ys.begin(), ys.end(), static_cast<double>(p.y) + o.search_dy_px);
    int best = -1, best_d = 1 << 20, second_d = 1 << 20;
    for (auto it = lo; it != hi; ++it) {
      const int j = order[static_cast<std::size_t>(it - ys.begin())];
      const double dx = static_cast<double>(p.x) - static_cast<double>(r.rectified[j].x);
      // The band reaches as far below 0 as above and below the row: a yaw shifts every disparity
      // of a bumped rig, and may shift the far ones below 0.
      if (dx < -o.search_dy_px || dx > o.max_disparity_px) continue;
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
  // An accepted match is the unique nearest descriptor, so the set does not depend on the order
  // of the keypoints; in the left keypoints' raster order the sums of the fits below do not
  // either (two keypoints never share a pixel).
  std::sort(out.begin(), out.end(), [](const Match& a, const Match& b) {
    return a.left.y < b.left.y || (a.left.y == b.left.y && a.left.x < b.left.x);
  });
  return out;
}

struct Mode {
  double offset = 0;   // mean of the differences within half of the peak
  double support = 0;  // their share of compared
};

// The most populated window of +-half among diffs (each within +-window), on a histogram of bins
// half / 2 wide; compared is the number of values the share is of.
std::optional<Mode> find_mode(const std::vector<double>& diffs, int compared, double window,
                              double half) {
  if (diffs.empty() || compared <= 0) return std::nullopt;
  const double bin = half / 2;
  const int bins = static_cast<int>(std::ceil(2 * window / bin));
  std::vector<int> hist(static_cast<std::size_t>(bins), 0);
  for (const double d : diffs)
    hist[static_cast<std::size_t>(std::clamp(static_cast<int>((d + window) / bin), 0, bins - 1))]++;
  int best = 0, best_count = -1;
  for (int i = 0; i < bins; ++i) {
    int count = 0;
    for (int j = std::max(0, i - 2); j <= std::min(bins - 1, i + 2); ++j) count += hist[j];
    if (count > best_count) {
      best_count = count;
      best = i;
    }
  }
  const double centre = -window + (best + 0.5) * bin;
  double sum = 0;
  int n = 0;
  for (const double d : diffs)
    if (std::abs(d - centre) <= half) {
      sum += d;
      ++n;
    }
  if (n == 0) return std::nullopt;
  return Mode{sum / n, static_cast<double>(n) / compared};
}

// The background disparity at a left rectified pixel (nearest sampling point; +inf if unknown).
float background_at(const BackgroundModel& bg, cv::Point2d p) {
  const int c = static_cast<int>(std::lround(p.x / bg.stride));
  const int r = static_cast<int>(std::lround(p.y / bg.stride));
  if (r < 0 || c < 0 || r >= bg.disparity.rows || c >= bg.disparity.cols)
    return std::numeric_limits<float>::infinity();
  return bg.disparity.at<float>(r, c);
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
      residual[i] = std::abs(
          dy[i] - (fit.a + fit.b * (m[i].left.x - centre.x) + fit.c * (m[i].left.y - centre.y)));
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

namespace rig_detail {

const std::array<std::array<std::int8_t, 4>, kPairs>& upright_pattern() {
  // Each coordinate the sum of four uniform integers in [-4, 4] (about a Gaussian of sigma 5.2,
  // BRIEF's "G II" sampling of a 31 px patch), clipped to [-15, 15]; a pair of two equal points
  // is drawn again. splitmix64 from a fixed seed: the same pattern on every build.
  static const std::array<std::array<std::int8_t, 4>, kPairs> pattern = [] {
    std::array<std::array<std::int8_t, 4>, kPairs> p{};
    std::uint64_t state = 0x5eed0f0b71e5ULL;
    const auto next = [&state] {
      std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
      z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
      z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
      return z ^ (z >> 31);
    };
    const auto coordinate = [&next] {
      int sum = 0;
      for (int k = 0; k < 4; ++k) sum += static_cast<int>(next() % 9) - 4;
      return static_cast<std::int8_t>(std::clamp(sum, -15, 15));
    };
    for (auto& pair : p) {
      do {
        for (std::int8_t& c : pair) c = coordinate();
      } while (pair[0] == pair[2] && pair[1] == pair[3]);
    }
    return p;
  }();
  return pattern;
}

void fast_corners(const cv::Mat& grey, int max_features, int threshold,
                  std::vector<cv::KeyPoint>& keypoints) {
  keypoints.clear();
  cv::FAST(grey, keypoints, threshold, true);
  cv::KeyPointsFilter::runByImageBorder(keypoints, grey.size(), kEdge);
  cv::KeyPointsFilter::retainBest(keypoints, max_features);
}

void descriptor_blur(const cv::Mat& grey, cv::Mat& blurred) {
  // Only the interior the descriptors read: corners are kEdge from an edge, a patch reaches 15 px
  // from its corner. On a view of the interior OpenCV blurs with the pixels around it (no border
  // made up) and takes its separable filter, a third cheaper than the bit-exact fixed-point path
  // it takes for a whole image.
  blurred.create(grey.size(), CV_8U);
  blurred.setTo(0);
  const int m = kBlurMargin;
  if (grey.cols <= 2 * m || grey.rows <= 2 * m) return;
  const cv::Rect inside(m, m, grey.cols - 2 * m, grey.rows - 2 * m);
  cv::Mat out = blurred(inside);
  cv::GaussianBlur(grey(inside), out, cv::Size(7, 7), 2, 2, cv::BORDER_REFLECT_101);
}

void upright_descriptors(const cv::Mat& blurred, const std::vector<cv::KeyPoint>& keypoints,
                         cv::Mat& descriptors) {
  if (blurred.type() != CV_8UC1) throw Error("rig check descriptors need an 8-bit grey image");
  descriptors.create(static_cast<int>(keypoints.size()), kDescriptorBytes, CV_8U);
  const auto& pattern = upright_pattern();
  const std::ptrdiff_t step = static_cast<std::ptrdiff_t>(blurred.step[0]);
  std::array<std::ptrdiff_t, 2 * kPairs> offset{};
  for (int i = 0; i < kPairs; ++i) {
    offset[2 * i] = pattern[i][1] * step + pattern[i][0];
    offset[2 * i + 1] = pattern[i][3] * step + pattern[i][2];
  }
  for (std::size_t j = 0; j < keypoints.size(); ++j) {
    const int x = cvRound(keypoints[j].pt.x), y = cvRound(keypoints[j].pt.y);
    if (x < 15 || y < 15 || x >= blurred.cols - 15 || y >= blurred.rows - 15)
      throw Error("rig check descriptor patch outside the image at (" + std::to_string(x) + ", " +
                  std::to_string(y) + ")");
    const std::uint8_t* centre = blurred.ptr<std::uint8_t>(y) + x;
    std::uint8_t* desc = descriptors.ptr<std::uint8_t>(static_cast<int>(j));
    const std::ptrdiff_t* o = offset.data();
    for (int byte = 0; byte < kDescriptorBytes; ++byte, o += 16) {
      unsigned bits = 0;
      for (int k = 0; k < 8; ++k)
        bits |= static_cast<unsigned>(centre[o[2 * k]] < centre[o[2 * k + 1]]) << k;
      desc[byte] = static_cast<std::uint8_t>(bits);
    }
  }
}

void upright_descriptors_reference(const cv::Mat& blurred,
                                   const std::vector<cv::KeyPoint>& keypoints,
                                   cv::Mat& descriptors) {
  descriptors = cv::Mat::zeros(static_cast<int>(keypoints.size()), kDescriptorBytes, CV_8U);
  const auto& pattern = upright_pattern();
  for (std::size_t j = 0; j < keypoints.size(); ++j) {
    const int x = cvRound(keypoints[j].pt.x), y = cvRound(keypoints[j].pt.y);
    for (int i = 0; i < kPairs; ++i) {
      const std::uint8_t a = blurred.at<std::uint8_t>(y + pattern[i][1], x + pattern[i][0]);
      const std::uint8_t b = blurred.at<std::uint8_t>(y + pattern[i][3], x + pattern[i][2]);
      if (a < b) descriptors.at<std::uint8_t>(static_cast<int>(j), i / 8) |= 1U << (i % 8);
    }
  }
}

}  // namespace rig_detail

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
                 "rig_check.max_disparity_px", fixed(max_disparity_px, 2),
                 "a positive number of px");
  require_option(search_dy_px > 0 && search_dy_px <= 200, "rig_check.search_dy_px",
                 fixed(search_dy_px, 2), "(0, 200] px");
  require_option(min_matches >= 6 && min_matches <= 5000, "rig_check.min_matches",
                 std::to_string(min_matches), "6 to 5000");
  require_option(max_vertical_px > 0 && std::isfinite(max_vertical_px), "rig_check.max_vertical_px",
                 fixed(max_vertical_px, 3), "a positive number of px");
  require_option(max_offset_px > 0 && std::isfinite(max_offset_px), "rig_check.max_offset_px",
                 fixed(max_offset_px, 3), "a positive number of px");
  require_option(offset_window_px > max_offset_px && std::isfinite(offset_window_px),
                 "rig_check.offset_window_px", fixed(offset_window_px, 3),
                 "more than rig_check.max_offset_px");
  require_option(mode_half_width_px > 0 && mode_half_width_px < offset_window_px,
                 "rig_check.mode_half_width_px", fixed(mode_half_width_px, 3),
                 "(0, rig_check.offset_window_px) px");
  require_option(max_feature_offset_px > 0 && max_feature_offset_px < search_dy_px,
                 "rig_check.max_feature_offset_px", fixed(max_feature_offset_px, 3),
                 "(0, rig_check.search_dy_px) px");
  require_option(feature_half_width_px > 0 && feature_half_width_px < search_dy_px,
                 "rig_check.feature_half_width_px", fixed(feature_half_width_px, 3),
                 "(0, rig_check.search_dy_px) px");
  require_option(min_support > 0 && min_support <= 1, "rig_check.min_support",
                 fixed(min_support, 3), "a share in (0, 1]");
  require_option(min_background_points >= 1, "rig_check.min_background_points",
                 std::to_string(min_background_points), "at least 1");
  require_option(raise_n >= 1 && raise_n <= 30, "rig_check.raise_n", std::to_string(raise_n),
                 "1 to 30 frames (the fault must rise within 1 s at 30 fps)");
  require_option(raise_k >= 1 && raise_k <= raise_n, "rig_check.raise_k", std::to_string(raise_k),
                 "1 to rig_check.raise_n (" + std::to_string(raise_n) + ")");
  require_option(feature_every * raise_n <= 30, "rig_check.feature_every",
                 std::to_string(feature_every),
                 "at most 30 / rig_check.raise_n (" + std::to_string(raise_n) +
                     "): the feature check's window of raise_n runs must fit in 30 frames (1 s)");
  require_option(clear_frames >= 1 && clear_frames <= 10000, "rig_check.clear_frames",
                 std::to_string(clear_frames), "1 to 10000 frames");
}

std::ostream& operator<<(std::ostream& os, const RigCheckResult& r) {
  os << "{matches " << r.matches << ", inliers " << r.inliers << ", vertical "
     << (r.vertical_px ? fixed(*r.vertical_px, 2) : "-") << " px (offset "
     << fixed(r.dy_offset_px, 2) << ", slope " << fixed(r.dy_slope, 5) << "), background "
     << r.background_points << " points, offset " << (r.offset_px ? fixed(*r.offset_px, 2) : "-")
     << " px, support " << percent(r.support) << ", feature offset "
     << (r.feature_offset_px ? fixed(*r.feature_offset_px, 2) : "-") << " px (support "
     << percent(r.feature_support) << " of " << r.feature_compared << ")"
     << (r.suspect ? ", suspect" : "") << (r.raised ? ", raised" : "") << "}";
  return os;
}

RigCheck::RigCheck(const Rig& rig, RigCheckOptions options) : rig_(rig), options_(options) {
  options_.validate();
}

void RigCheck::feature_evidence(const cv::Mat& left, const cv::Mat& right,
                                const BackgroundModel* background, RigCheckResult& result) const {
  std::array<int, 2> start = {0, 0};
  feature_evidence(left, right, background, result, start);
}

void RigCheck::feature_evidence(const cv::Mat& left, const cv::Mat& right,
                                const BackgroundModel* background, RigCheckResult& result,
                                std::array<int, 2>& start) const {
  result.features_run = true;
  if (left.empty() || right.empty() || left.depth() != CV_8U || right.depth() != CV_8U) return;
  // One pyramid level: a bump of a few degrees does not change the scale, and level-0 corners are
  // the most precise. The two images one after the other, on the calling thread: run on OpenCV's
  // pool (TBB) the ThreadSanitizer pass cannot see the hand-over and fails every threaded test,
  // and the CPU cost is the same either way. start: per image, the FAST threshold to try first
  // (0: fast_threshold only); on return the next frame's, three quarters of the way from
  // fast_threshold to the lowest score kept now.
  std::array<int, 2> boundary = {0, 0};
  const auto next_start = [&](int b) {
    return options_.adaptive_fast ? options_.fast_threshold + (b - options_.fast_threshold) * 3 / 4
                                  : 0;
  };
  const Features l = detect(left, options_, start[0], rig_.K1, rig_.D1, rig_.R1, rig_.P1,
                            boundary[0], result.fast_retries);
  const Features r = detect(right, options_, start[1], rig_.K2, rig_.D2, rig_.R2, rig_.P2,
                            boundary[1], result.fast_retries);
  start = {next_start(boundary[0]), next_start(boundary[1])};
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
  if (!background || background->image_size != rig_.image_size) return;
  // The matches' disparity against the background's: the dense disparity cannot follow a yaw that
  // pushes the far cell below 0 or past the engine's range, the matches can.
  std::vector<double> diffs;
  int compared = 0;
  const double w = options_.search_dy_px;
  for (const Match& m : matches) {
    const float bg = background_at(*background, m.left);
    if (!std::isfinite(bg)) continue;
    ++compared;
    const double diff = (m.left.x - m.right.x) - static_cast<double>(bg);
    if (std::abs(diff) < w) diffs.push_back(diff);
  }
  result.feature_compared = compared;
  if (compared < options_.min_matches) return;
  const std::optional<Mode> mode = find_mode(diffs, compared, w, options_.feature_half_width_px);
  if (!mode) return;
  result.feature_support = mode->support;
  if (mode->support >= options_.min_support) result.feature_offset_px = mode->offset;
}

void RigCheck::background_evidence(const cv::Mat& disparity, const BackgroundModel& background,
                                   RigCheckResult& result) const {
  if (disparity.empty() || disparity.type() != CV_32F || disparity.size() != background.image_size)
    return;
  const double w = options_.offset_window_px;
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
      if (std::abs(diff) < w) diffs.push_back(diff);
    }
  }
  result.background_points = compared;
  if (compared < options_.min_background_points) return;
  const std::optional<Mode> mode = find_mode(diffs, compared, w, options_.mode_half_width_px);
  if (!mode) return;
  result.support = mode->support;
  if (mode->support >= options_.min_support) result.offset_px = mode->offset;
}

std::optional<Fault> RigCheck::update(const cv::Mat& left, const cv::Mat& right,
                                      const cv::Mat& disparity, const BackgroundModel* background) {
  if (!options_.enabled) return std::nullopt;
  Stopwatch watch;
  RigCheckResult r;
  auto push = [&](std::deque<char>& window, bool suspect) {
    window.push_back(suspect ? 1 : 0);
    while (static_cast<int>(window.size()) > options_.raise_n) window.pop_front();
    return static_cast<int>(std::count(window.begin(), window.end(), 1)) >= options_.raise_k;
  };
  bool raise = false;
  if (frames_++ % static_cast<std::uint64_t>(options_.feature_every) == 0) {
    feature_evidence(left, right, background, r, fast_start_);
    if (r.vertical_px || r.feature_offset_px) {
      last_feature_suspect_ =
          r.vertical_px.value_or(0) > options_.max_vertical_px ||
          std::abs(r.feature_offset_px.value_or(0)) > options_.max_feature_offset_px;
      raise = push(feature_window_, *last_feature_suspect_);
    } else {
      last_feature_suspect_.reset();
    }
    last_features_ = r;
  } else {
    // Between its runs the latest feature verdict stands for the frame (its window counts runs).
    r = last_features_;
    r.features_run = false;
    r.background_points = 0;
    r.offset_px.reset();
    r.support = 0;
  }
  if (background) background_evidence(disparity, *background, r);
  const bool background_suspect = r.offset_px && std::abs(*r.offset_px) > options_.max_offset_px;
  if (r.offset_px) raise = push(background_window_, background_suspect) || raise;
  r.suspect = last_feature_suspect_.value_or(false) || background_suspect;
  const bool verdict = last_feature_suspect_.has_value() || r.offset_px.has_value();
  if (!raised_ && raise) {
    raised_ = true;
    clean_run_ = 0;
    evidence_ = r;
  } else if (raised_) {
    clean_run_ = r.suspect ? 0 : (verdict ? clean_run_ + 1 : clean_run_);
    if (clean_run_ >= options_.clear_frames) {
      raised_ = false;
      feature_window_.clear();
      background_window_.clear();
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
