#include "headloc/monitor/foreground.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/zones.h"

namespace headloc {

namespace {

constexpr float kInvalid = std::numeric_limits<float>::infinity();

// The validity mask presence applies (measured_only with a mask), checked against the
// disparity's size; nullptr when none applies.
const cv::Mat* presence_mask(const cv::Mat& disparity, const cv::Mat& valid,
                             const PresenceOptions& options) {
  if (!options.measured_only || valid.empty() || disparity.empty()) return nullptr;
  if (valid.size() != disparity.size() || valid.type() != CV_8UC1)
    throw Error("presence: the validity mask is " + std::to_string(valid.cols) + "x" +
                std::to_string(valid.rows) + ", the disparity " + std::to_string(disparity.cols) +
                "x" + std::to_string(disparity.rows));
  return &valid;
}

// mask: presence_mask's (nullptr: none); a masked-out point is invalid.
cv::Mat sample_disparity(const cv::Mat& disparity, int stride, const cv::Mat* mask) {
  const int rows = (disparity.rows + stride - 1) / stride;
  const int cols = (disparity.cols + stride - 1) / stride;
  cv::Mat out(rows, cols, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const float* src = disparity.ptr<float>(r * stride);
    const uchar* m = mask ? mask->ptr<uchar>(r * stride) : nullptr;
    float* dst = out.ptr<float>(r);
    for (int c = 0; c < cols; ++c) {
      const float d = src[c * stride];
      dst[c] = (std::isfinite(d) && d > 0 && !(m && m[c * stride] == 0)) ? d : kInvalid;
    }
  }
  return out;
}

std::string num(double v) { return significant(v); }

}  // namespace

void PresenceOptions::validate() const {
  require_option(stride >= 1 && stride <= 32, "presence.stride", std::to_string(stride),
                 "1 to 32 pixels");
  require_option(learn_frames >= 1 && learn_frames <= 10000, "presence.learn_frames",
                 std::to_string(learn_frames), "1 to 10000");
  require_option(min_valid_share > 0 && min_valid_share <= 1, "presence.min_valid_share",
                 num(min_valid_share), "a share in (0, 1]");
  require_option(margin_px > 0 && std::isfinite(margin_px), "presence.margin_px", num(margin_px),
                 "a positive number of pixels");
  require_option(min_height_m >= 0 && std::isfinite(min_height_m), "presence.min_height_m",
                 num(min_height_m), ">= 0 metres");
  require_option(max_height_m > min_height_m && std::isfinite(max_height_m),
                 "presence.max_height_m", num(max_height_m), "more than presence.min_height_m");
  require_option(cell_m > 0 && cell_m <= 1, "presence.cell_m", num(cell_m), "(0, 1] metres");
  require_option(min_points_per_cell >= 1, "presence.min_points_per_cell",
                 std::to_string(min_points_per_cell), ">= 1");
  require_option(min_volume_m3 >= 0 && std::isfinite(min_volume_m3), "presence.min_volume_m3",
                 num(min_volume_m3), ">= 0 cubic metres (0 disables presence detection)");
  require_option(nearest_rank >= 1 && nearest_rank <= 64, "presence.nearest_rank",
                 std::to_string(nearest_rank), "1 to 64 points");
}

RankedNearest::RankedNearest(int rank) : rank_(rank) {
  if (rank < 1) throw Error("RankedNearest: rank " + std::to_string(rank) + ", expected >= 1");
  kept_.reserve(static_cast<std::size_t>(rank));
}

void RankedNearest::add(const FloorPoint& p) {
  ++count_;
  if (static_cast<int>(kept_.size()) == rank_ && !(p.distance_m < kept_.back().distance_m)) return;
  // After the last kept point of the same distance: ties keep the first seen.
  const auto at = std::upper_bound(kept_.begin(), kept_.end(), p.distance_m,
                                   [](double d, const FloorPoint& q) { return d < q.distance_m; });
  kept_.insert(at, p);
  if (static_cast<int>(kept_.size()) > rank_) kept_.pop_back();
}

void RankedNearest::merge(const RankedNearest& other) {
  const int count = count_ + other.count_;
  for (const FloorPoint& p : other.kept_) add(p);
  count_ = count;
}

std::optional<FloorPoint> RankedNearest::ranked() const {
  if (kept_.empty()) return std::nullopt;
  return count_ >= rank_ ? kept_.back() : kept_.front();
}

std::optional<FloorPoint> ranked_nearest_reference(std::vector<FloorPoint> points, int rank) {
  if (points.empty()) return std::nullopt;
  std::stable_sort(points.begin(), points.end(), [](const FloorPoint& a, const FloorPoint& b) {
    return a.distance_m < b.distance_m;
  });
  return static_cast<int>(points.size()) >= rank ? points[static_cast<std::size_t>(rank - 1)]
                                                 : points.front();
}

cv::Mat presence_disparity(const cv::Mat& disparity, const cv::Mat& valid,
                           const PresenceOptions& options) {
  const cv::Mat* mask = presence_mask(disparity, valid, options);
  if (!mask) return disparity;
  cv::Mat measured = disparity.clone();
  measured.setTo(std::numeric_limits<double>::infinity(), valid == 0);
  return measured;
}

BackgroundLearner::BackgroundLearner(PresenceOptions options) : options_(options) {
  options_.validate();
}

void BackgroundLearner::add(const cv::Mat& disparity, const cv::Mat& valid) {
  if (disparity.type() != CV_32F)
    throw Error("background learning: the disparity map must be float (CV_32F)");
  if (samples_.empty()) size_ = disparity.size();
  if (disparity.size() != size_)
    throw Error("background learning: disparity maps change size (" + std::to_string(size_.width) +
                "x" + std::to_string(size_.height) + " then " + std::to_string(disparity.cols) +
                "x" + std::to_string(disparity.rows) + ")");
  samples_.push_back(
      sample_disparity(disparity, options_.stride, presence_mask(disparity, valid, options_)));
}

BackgroundModel BackgroundLearner::finish() const {
  if (samples_.empty()) throw Error("background learning: no frame was seen");
  BackgroundModel m;
  m.image_size = size_;
  m.stride = options_.stride;
  m.frames = frames();
  m.disparity.create(samples_[0].size(), CV_32F);
  const auto needed = static_cast<std::size_t>(
      std::ceil(options_.min_valid_share * static_cast<double>(samples_.size())));
  std::vector<float> values;
  for (int r = 0; r < m.disparity.rows; ++r)
    for (int c = 0; c < m.disparity.cols; ++c) {
      values.clear();
      for (const cv::Mat& s : samples_) {
        const float d = s.at<float>(r, c);
        if (std::isfinite(d)) values.push_back(d);
      }
      if (values.empty() || values.size() < needed) {
        m.disparity.at<float>(r, c) = kInvalid;
        continue;
      }
      auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
      std::nth_element(values.begin(), mid, values.end());
      m.disparity.at<float>(r, c) = *mid;
    }
  return m;
}

void write_background(const BackgroundModel& model, const std::filesystem::path& path) {
  if (model.disparity.empty() || model.disparity.type() != CV_32F || model.stride < 1)
    throw Error("background: nothing to write (empty model)");
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    // FileStorage picks the format by extension; the temporary keeps the target's.
    cv::FileStorage fs(tmp.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) throw FileError(tmp, "cannot be written");
    fs << "image_width" << model.image_size.width << "image_height" << model.image_size.height
       << "stride" << model.stride << "frames" << model.frames;
    // +inf is not portable YAML; store unknown as -1.
    cv::Mat stored = model.disparity.clone();
    stored.setTo(cv::Scalar(-1.0), stored == static_cast<double>(kInvalid));
    fs << "disparity" << stored;
    fs.release();
  });
}

BackgroundModel read_background(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path))
    throw FileError(path,
                    "no such background file; learn one with --learn-background from an "
                    "empty cell");
  cv::FileStorage fs;
  try {
    fs.open(path.string(), cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML);
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("not a background file: ") + e.what());
  }
  if (!fs.isOpened()) throw FileError(path, "cannot be read as a background file");
  auto get_int = [&](const char* key) {
    const cv::FileNode n = fs[key];
    if (n.empty() || !n.isInt())
      throw FileError(path, std::string("key '") + key + "' missing or not an integer");
    return static_cast<int>(n);
  };
  BackgroundModel m;
  m.image_size = {get_int("image_width"), get_int("image_height")};
  m.stride = get_int("stride");
  m.frames = get_int("frames");
  if (m.image_size.width <= 0 || m.image_size.height <= 0 || m.stride < 1 || m.stride > 32)
    throw FileError(path, "image size or stride out of range");
  cv::Mat d;
  try {
    fs["disparity"] >> d;
  } catch (const cv::Exception&) {
    d.release();
  }
  const int rows = (m.image_size.height + m.stride - 1) / m.stride;
  const int cols = (m.image_size.width + m.stride - 1) / m.stride;
  if (d.empty() || d.type() != CV_32F || d.rows != rows || d.cols != cols)
    throw FileError(path, "key 'disparity' must be a " + std::to_string(rows) + "x" +
                              std::to_string(cols) + " float matrix");
  d.setTo(cv::Scalar(static_cast<double>(kInvalid)), d < 0);
  m.disparity = d;
  return m;
}

double disparity_coverage(const cv::Mat& disparity, int stride) {
  if (disparity.empty()) return 0;
  int valid = 0, total = 0;
  for (int r = 0; r < disparity.rows; r += stride) {
    const float* p = disparity.ptr<float>(r);
    for (int c = 0; c < disparity.cols; c += stride, ++total)
      if (std::isfinite(p[c]) && p[c] > 0) ++valid;
  }
  return total ? static_cast<double>(valid) / total : 0.0;
}

ForegroundResult find_foreground(const cv::Mat& disparity, const BackgroundModel& background,
                                 const cv::Matx44d& Q, const cv::Vec4d& floor,
                                 const cv::Vec3d& hazard_left, const PresenceOptions& options,
                                 const cv::Mat& valid) {
  Stopwatch watch;
  ForegroundResult out;
  if (disparity.type() != CV_32F || disparity.size() != background.image_size)
    throw Error("foreground: disparity is " + std::to_string(disparity.cols) + "x" +
                std::to_string(disparity.rows) + ", the background was learned at " +
                std::to_string(background.image_size.width) + "x" +
                std::to_string(background.image_size.height));
  const cv::Mat* mask = presence_mask(disparity, valid, options);
  // Floor basis: e1, e2 orthonormal, perpendicular to n.
  const cv::Vec3d n(floor[0], floor[1], floor[2]);
  const cv::Vec3d helper = std::abs(n[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0);
  const cv::Vec3d e1 = cv::normalize(helper - helper.dot(n) * n);
  const cv::Vec3d e2 = n.cross(e1);

  struct Cell {
    int points = 0;
    double max_height = 0;
    double min_height = std::numeric_limits<double>::infinity();
    cv::Vec3d sum{0, 0, 0};
    RankedNearest nearest;
    double closest_distance = std::numeric_limits<double>::infinity();
  };
  std::map<std::pair<int, int>, Cell> cells;
  const int s = background.stride;
  for (int r = 0; r < background.disparity.rows; ++r) {
    const float* bg = background.disparity.ptr<float>(r);
    const float* d = disparity.ptr<float>(r * s);
    const uchar* m = mask ? mask->ptr<uchar>(r * s) : nullptr;
    for (int c = 0; c < background.disparity.cols; ++c) {
      const float dv = d[c * s];
      if (!(std::isfinite(dv) && dv > 0) || (m && m[c * s] == 0)) continue;
      if (std::isfinite(bg[c]) &&
          static_cast<double>(dv) <= static_cast<double>(bg[c]) + options.margin_px)
        continue;
      const cv::Vec4d h = Q * cv::Vec4d(c * s, r * s, static_cast<double>(dv), 1.0);
      if (!(std::abs(h[3]) > 0)) continue;
      const cv::Vec3d p(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
      const double height = height_above_floor(p, floor);
      if (height < options.min_height_m || height > options.max_height_m) continue;
      ++out.foreground_points;
      const std::pair<int, int> key{static_cast<int>(std::floor(p.dot(e1) / options.cell_m)),
                                    static_cast<int>(std::floor(p.dot(e2) / options.cell_m))};
      auto found = cells.find(key);
      if (found == cells.end())
        found = cells.emplace(key, Cell{.nearest = RankedNearest(options.nearest_rank)}).first;
      Cell& cell = found->second;
      cell.points++;
      cell.max_height = std::max(cell.max_height, height);
      cell.min_height = std::min(cell.min_height, height);
      cell.sum += p;
      const double dist = floor_distance(hazard_left, p, floor);
      cell.nearest.add({p, dist});
      cell.closest_distance = std::min(cell.closest_distance, dist);
    }
  }
  // 8-connected components of occupied cells.
  std::map<std::pair<int, int>, int> label;
  for (const auto& [key, cell] : cells)
    if (cell.points >= options.min_points_per_cell) label[key] = -1;
  const double cell_area = options.cell_m * options.cell_m;
  for (auto& [key, lab] : label) {
    if (lab >= 0) continue;
    const int id = static_cast<int>(out.blobs.size());
    ForegroundBlob blob;
    blob.closest_distance_m = std::numeric_limits<double>::infinity();
    blob.min_height_m = std::numeric_limits<double>::infinity();
    RankedNearest nearest(options.nearest_rank);
    cv::Vec3d sum(0, 0, 0);
    std::vector<std::pair<int, int>> stack{key};
    lab = id;
    while (!stack.empty()) {
      const auto k = stack.back();
      stack.pop_back();
      const Cell& cell = cells.at(k);
      blob.cells++;
      blob.points += cell.points;
      blob.volume_m3 += cell_area * cell.max_height;
      blob.max_height_m = std::max(blob.max_height_m, cell.max_height);
      blob.min_height_m = std::min(blob.min_height_m, cell.min_height);
      sum += cell.sum;
      const cv::Vec3d mean = cell.sum / static_cast<double>(cell.points);
      blob.footprint_left.push_back(mean - height_above_floor(mean, floor) * n);
      nearest.merge(cell.nearest);
      blob.closest_distance_m = std::min(blob.closest_distance_m, cell.closest_distance);
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy) {
          const auto it = label.find({k.first + dx, k.second + dy});
          if (it != label.end() && it->second < 0) {
            it->second = id;
            stack.push_back(it->first);
          }
        }
    }
    blob.centroid_left = sum / static_cast<double>(blob.points);
    const FloorPoint ranked = *nearest.ranked();  // a blob has at least one point
    blob.nearest_left = ranked.p_left;
    blob.nearest_distance_m = ranked.distance_m;
    out.total_volume_m3 += blob.volume_m3;
    out.blobs.push_back(blob);
  }
  std::sort(
      out.blobs.begin(), out.blobs.end(),
      [](const ForegroundBlob& a, const ForegroundBlob& b) { return a.volume_m3 > b.volume_m3; });
  out.time_ms = watch.elapsed_ms();
  return out;
}

}  // namespace headloc
