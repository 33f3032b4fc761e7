#include "headloc/stereo/evaluation.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <map>
#include <ostream>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/stereo/disparity.h"

namespace headloc {

cv::Mat load_ground_truth(const std::filesystem::path& path, double scale) {
  if (path.extension() == ".pfm") {
    cv::Mat gt = read_pfm(path);
    if (gt.channels() != 1) throw FileError(path, "ground truth must be a 1-channel PFM");
    cv::patchNaNs(gt, static_cast<double>(kInvalidDisparity));
    return gt;
  }
  if (!(scale > 0)) throw Error("ground-truth scale must be > 0, got " + std::to_string(scale));
  const cv::Mat raw = load_image(path, ImageMode::kAsIs);
  if (raw.channels() != 1 || (raw.depth() != CV_8U && raw.depth() != CV_16U))
    throw FileError(path, "ground truth must be 8- or 16-bit grey, got " + describe(raw));
  cv::Mat gt;
  raw.convertTo(gt, CV_32F, 1.0 / scale);
  gt.setTo(static_cast<double>(kInvalidDisparity), raw == 0);
  return gt;
}

DisparityScore score_disparity(const cv::Mat& estimate, const cv::Mat& gt) {
  CV_Assert(estimate.type() == CV_32FC1 && gt.type() == CV_32FC1 && estimate.size() == gt.size());
  DisparityScore s;
  size_t bad1 = 0, bad2 = 0, covered = 0, bad1_covered = 0;
  double abs_sum = 0;
  for (int y = 0; y < gt.rows; ++y) {
    const float* g = gt.ptr<float>(y);
    const float* e = estimate.ptr<float>(y);
    for (int x = 0; x < gt.cols; ++x) {
      if (!std::isfinite(g[x])) continue;
      ++s.known;
      if (!std::isfinite(e[x])) {
        ++bad1, ++bad2;
        continue;
      }
      ++covered;
      const double err = std::abs(static_cast<double>(e[x]) - static_cast<double>(g[x]));
      abs_sum += err;
      if (err > 1.0) ++bad1, ++bad1_covered;
      if (err > 2.0) ++bad2;
    }
  }
  if (s.known == 0) return s;
  const double n = static_cast<double>(s.known);
  s.bad1 = static_cast<double>(bad1) / n;
  s.bad2 = static_cast<double>(bad2) / n;
  s.coverage = static_cast<double>(covered) / n;
  if (covered > 0) {
    s.bad1_measured = static_cast<double>(bad1_covered) / static_cast<double>(covered);
    s.mean_abs_error = abs_sum / static_cast<double>(covered);
  }
  return s;
}

std::ostream& operator<<(std::ostream& os, const DisparityScore& s) {
  return os << std::fixed << std::setprecision(2) << "bad1 " << 100 * s.bad1 << "%, bad2 "
            << 100 * s.bad2 << "%, coverage " << 100 * s.coverage << "%, bad1 of measured "
            << 100 * s.bad1_measured << "%, MAE " << s.mean_abs_error << " px over " << s.known
            << " px";
}

DisparityScore score_disparity(const cv::Mat& estimate, const cv::Mat& mask, const cv::Mat& gt) {
  CV_Assert(mask.type() == CV_8UC1 && mask.size() == estimate.size());
  cv::Mat masked(estimate.size(), CV_32FC1, cv::Scalar(static_cast<double>(kInvalidDisparity)));
  estimate.copyTo(masked, mask);
  return score_disparity(masked, gt);
}

ConfidenceRanking::ConfidenceRanking(const cv::Mat& estimate, const cv::Mat& confidence,
                                     const cv::Mat& gt) {
  CV_Assert(estimate.type() == CV_32FC1 && confidence.type() == CV_32FC1 && gt.type() == CV_32FC1 &&
            estimate.size() == gt.size() && confidence.size() == gt.size());
  std::vector<std::pair<float, bool>> ranked;  // confidence, bad
  for (int y = 0; y < gt.rows; ++y) {
    const float* g = gt.ptr<float>(y);
    const float* e = estimate.ptr<float>(y);
    const float* c = confidence.ptr<float>(y);
    for (int x = 0; x < gt.cols; ++x) {
      if (!std::isfinite(g[x])) continue;
      ++known_;
      if (std::isfinite(e[x])) ranked.emplace_back(c[x], std::abs(e[x] - g[x]) > 1.0f);
    }
  }
  std::stable_sort(ranked.begin(), ranked.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  confidence_.reserve(ranked.size());
  bad_before_.assign(ranked.size() + 1, 0);
  for (size_t i = 0; i < ranked.size(); ++i) {
    confidence_.push_back(ranked[i].first);
    bad_before_[i + 1] = bad_before_[i] + (ranked[i].second ? 1 : 0);
  }
}

SparsificationPoint ConfidenceRanking::take(size_t n) const {
  SparsificationPoint p;
  p.coverage = known_ == 0 ? 0 : static_cast<double>(n) / static_cast<double>(known_);
  if (n == 0 || n > confidence_.size()) {
    p.bad1 = std::numeric_limits<double>::quiet_NaN();
    return p;
  }
  p.bad1 = static_cast<double>(bad_before_[n]) / static_cast<double>(n);
  p.threshold = confidence_[n - 1];
  return p;
}

SparsificationPoint ConfidenceRanking::at_coverage(double k) const {
  SparsificationPoint p = take(static_cast<size_t>(std::llround(k * static_cast<double>(known_))));
  p.coverage = k;
  return p;
}

SparsificationPoint ConfidenceRanking::at_threshold(float threshold) const {
  // confidence_ is descending: the first element below the threshold ends the mask.
  const auto end = std::upper_bound(confidence_.begin(), confidence_.end(), threshold,
                                    [](float t, float c) { return c < t; });
  return take(static_cast<size_t>(end - confidence_.begin()));
}

double ConfidenceRanking::measured_share() const {
  return known_ == 0 ? 0 : static_cast<double>(confidence_.size()) / static_cast<double>(known_);
}

namespace {

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

// "motorcycle_disp.npz (float32 arr_0) / disp0_derived.pfm" -> a file we can read (the .pfm).
std::string pick_gt_file(const std::string& cell) {
  std::istringstream in(cell);
  std::string word, first;
  while (in >> word) {
    if (first.empty()) first = word;
    if (word.size() > 4 && word.substr(word.size() - 4) == ".pfm") return word;
  }
  return first;
}

}  // namespace

std::vector<StereoScene> read_scene_list(const std::filesystem::path& dir) {
  const std::filesystem::path csv = dir / "scenes.csv";
  std::ifstream in(csv);
  if (!in) throw FileError(csv, "cannot open the scene list");
  std::string line;
  if (!std::getline(in, line)) throw FileError(csv, "empty scene list");
  std::map<std::string, size_t> col;
  {
    const std::vector<std::string> header = split_csv(line);
    for (size_t i = 0; i < header.size(); ++i) col[header[i]] = i;
  }
  for (const char* key : {"scene", "left", "right", "gt_left", "gt_divisor", "max_gt_disp_px"})
    if (!col.count(key)) throw FileError(csv, std::string("header lacks the column '") + key + "'");
  std::vector<StereoScene> scenes;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::vector<std::string> cells = split_csv(line);
    const auto cell = [&](const char* key) -> const std::string& {
      const size_t i = col.at(key);
      if (i >= cells.size())
        throw FileError(csv, "line " + std::to_string(line_no) + " has no '" + key + "' cell");
      return cells[i];
    };
    StereoScene s;
    s.name = cell("scene");
    const std::filesystem::path scene_dir = dir / s.name;
    s.left = scene_dir / cell("left");
    s.right = scene_dir / cell("right");
    s.gt = scene_dir / pick_gt_file(cell("gt_left"));
    try {
      s.gt_scale = std::stod(cell("gt_divisor"));
      const double max_gt = std::stod(cell("max_gt_disp_px"));
      s.max_disparity = static_cast<int>(std::ceil((max_gt + 1.0) / 16.0)) * 16;
    } catch (const std::exception&) {
      throw FileError(csv, "line " + std::to_string(line_no) + ": gt_divisor '" +
                               cell("gt_divisor") + "' or max_gt_disp_px '" +
                               cell("max_gt_disp_px") + "' is not a number");
    }
    for (const auto& p : {s.left, s.right, s.gt})
      if (!std::filesystem::exists(p))
        throw FileError(csv, "line " + std::to_string(line_no) + ": missing file " + p.string());
    scenes.push_back(std::move(s));
  }
  if (scenes.empty()) throw FileError(csv, "no scenes listed");
  return scenes;
}

cv::Mat from_opencv_fixed_point(const cv::Mat& d16) {
  CV_Assert(d16.type() == CV_16SC1);
  cv::Mat out;
  d16.convertTo(out, CV_32F, 1.0 / 16.0);
  out.setTo(static_cast<double>(kInvalidDisparity), d16 < 0);
  return out;
}

cv::Mat opencv_bm_disparity(const cv::Mat& left, const cv::Mat& right, int max_disparity,
                            int block) {
  cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(max_disparity, block);
  bm->setDisp12MaxDiff(1);
  bm->setSpeckleWindowSize(100);
  bm->setSpeckleRange(32);
  cv::Mat d16;
  bm->compute(left, right, d16);
  return from_opencv_fixed_point(d16);
}

cv::Mat opencv_sgbm_disparity(const cv::Mat& left, const cv::Mat& right, int max_disparity,
                              int uniqueness_ratio) {
  constexpr int kBlock = 5;
  cv::Ptr<cv::StereoSGBM> sgbm =
      cv::StereoSGBM::create(0, max_disparity, kBlock, 8 * kBlock * kBlock, 32 * kBlock * kBlock, 1,
                             63, uniqueness_ratio, 100, 32, cv::StereoSGBM::MODE_SGBM);
  cv::Mat d16;
  sgbm->compute(left, right, d16);
  return from_opencv_fixed_point(d16);
}

}  // namespace headloc
