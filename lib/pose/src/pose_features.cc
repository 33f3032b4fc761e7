#include "headloc/pose/pose_features.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "headloc/core/error.h"
#include "headloc/pose/pose_kernels.h"

namespace headloc {
namespace {

constexpr int kHogBins = 9;
constexpr double kReferenceBandM = 0.3;  // measured depths this close to z give Z_ref
constexpr int kMinReferencePixels = 10;

std::string str(double v) { return std::to_string(v); }

cv::HOGDescriptor make_hog(int size, int cells) {
  const int cell = size / cells;
  return cv::HOGDescriptor(cv::Size(size, size), cv::Size(2 * cell, 2 * cell), cv::Size(cell, cell),
                           cv::Size(cell, cell), kHogBins);
}

}  // namespace

void PoseFeatureOptions::validate() const {
  require_option(grid >= 4 && grid <= 32, "grid", std::to_string(grid), "4..32");
  require_option(border >= 0 && 2 * border <= grid - 2, "border", std::to_string(border),
                 "0..(grid - 2) / 2");
  require_option(window_m >= 0.1 && window_m <= 0.6, "window_m", str(window_m), "0.1..0.6");
  require_option(depth_range_m >= 0.02 && depth_range_m <= 0.5, "depth_range_m", str(depth_range_m),
                 "0.02..0.5");
  require_option(hog_size == 16 || hog_size == 32 || hog_size == 64, "hog_size",
                 std::to_string(hog_size), "16, 32 or 64");
  require_option(!symmetry || intensity, "symmetry", "on", "with intensity only");
  require_option(!pixels || (intensity && !symmetry), "pixels", "on",
                 "with intensity and without symmetry only");
  require_option((hog_cells == 2 || hog_cells == 4 || hog_cells == 8) && hog_size / hog_cells >= 4,
                 "hog_cells", std::to_string(hog_cells),
                 "2, 4 or 8, with hog_size / hog_cells >= 4");
}

int pose_depth_feature_count(const PoseFeatureOptions& o) {
  const int inner = o.grid - 2 * o.border;
  return inner * inner;
}

int pose_symmetry_feature_count(const PoseFeatureOptions& o) {
  return o.intensity && o.symmetry ? 3 * o.hog_size / 4 + 1 : 0;
}

int pose_intensity_feature_count(const PoseFeatureOptions& o) {
  // (cells - 1)^2 block positions, 2 x 2 cells each, kHogBins bins per cell.
  const int blocks = o.hog_cells - 1;
  if (o.intensity && o.pixels) return o.hog_size * o.hog_size;
  return o.intensity ? blocks * blocks * 4 * kHogBins + pose_symmetry_feature_count(o) : 0;
}

int pose_feature_count(const PoseFeatureOptions& o) {
  return pose_depth_feature_count(o) + pose_intensity_feature_count(o);
}

PoseCamera PoseCamera::from_rig(const Rig& rig) {
  PoseCamera c;
  c.focal_px = rig.focal_px();
  c.principal_px = {rig.P1(0, 2), rig.P1(1, 2)};
  c.baseline_m = rig.baseline_m();
  return c;
}

namespace {

void check_inputs(const cv::Mat& disparity, const cv::Mat& measured, const cv::Mat& left,
                  const PoseFeatureOptions& options) {
  if (disparity.type() != CV_32FC1 || disparity.empty()) {
    throw Error("pose features: the disparity must be a non-empty CV_32FC1 image");
  }
  if (!measured.empty() && (measured.type() != CV_8UC1 || measured.size() != disparity.size())) {
    throw Error("pose features: the measured mask must be CV_8UC1 of the disparity's size");
  }
  if (options.intensity &&
      (left.empty() || left.size() != disparity.size() || left.depth() != CV_8U ||
       (left.channels() != 1 && left.channels() != 3))) {
    throw Error("pose features: the left image must be 8-bit grey or BGR of the disparity's size");
  }
}

// The head window: options.window_m square at the head's depth, centred on its projection.
struct HeadWindow {
  double u0 = 0, v0 = 0, side = 0;  // its exact top-left corner and side, pixels
  cv::Rect rect;                    // rounded
  cv::Rect inside;                  // its part inside the image
};

std::optional<HeadWindow> head_window(const cv::Size& image, const PoseCamera& camera,
                                      const cv::Vec3d& center_left,
                                      const PoseFeatureOptions& options) {
  const double z = center_left[2];
  if (!(z > 0.05) || !std::isfinite(center_left[0]) || !std::isfinite(center_left[1])) {
    return std::nullopt;
  }
  const double f = camera.focal_px;
  HeadWindow w;
  w.side = options.window_m * f / z;
  w.u0 = f * center_left[0] / z + camera.principal_px.x - w.side / 2;
  w.v0 = f * center_left[1] / z + camera.principal_px.y - w.side / 2;
  w.rect = cv::Rect(static_cast<int>(std::lround(w.u0)), static_cast<int>(std::lround(w.v0)),
                    std::max(1, static_cast<int>(std::lround(w.side))),
                    std::max(1, static_cast<int>(std::lround(w.side))));
  w.inside = w.rect & cv::Rect(0, 0, image.width, image.height);
  if (w.inside.area() < w.rect.area() / 4 || w.side < options.grid) return std::nullopt;
  return w;
}

// A measured pixel: in the mask (if any) with a finite positive disparity.
bool measured_at(const float* d, const std::uint8_t* m, int u) {
  return (m == nullptr || m[u] != 0) && std::isfinite(d[u]) && d[u] > 0.f;
}

const std::uint8_t* mask_row(const cv::Mat& measured, int v) {
  return measured.empty() ? nullptr : measured.ptr<std::uint8_t>(v);
}

// Z_ref: median measured depth of the window's middle half near the head's depth z.
std::optional<double> reference_depth(const cv::Mat& disparity, const cv::Mat& measured,
                                      const HeadWindow& w, double fb, double z) {
  std::vector<float> ref;
  const cv::Rect middle = cv::Rect(w.rect.x + w.rect.width / 4, w.rect.y + w.rect.height / 4,
                                   w.rect.width / 2, w.rect.height / 2) &
                          w.inside;
  for (int v = middle.y; v < middle.y + middle.height; ++v) {
    const float* d = disparity.ptr<float>(v);
    const std::uint8_t* m = mask_row(measured, v);
    for (int u = middle.x; u < middle.x + middle.width; ++u) {
      if (!measured_at(d, m, u)) continue;
      const double depth = fb / static_cast<double>(d[u]);
      if (std::abs(depth - z) < kReferenceBandM) ref.push_back(static_cast<float>(depth));
    }
  }
  if (static_cast<int>(ref.size()) < kMinReferencePixels) return std::nullopt;
  std::nth_element(ref.begin(), ref.begin() + static_cast<std::ptrdiff_t>(ref.size() / 2),
                   ref.end());
  return static_cast<double>(ref[ref.size() / 2]);
}

// The seed's features: the mean normalised depth of each inner grid cell over its measured
// pixels (+1 without any) into values[0 .. inner^2); returns the measured share of the inner cells.
double depth_cells(const cv::Mat& disparity, const cv::Mat& measured, const HeadWindow& w,
                   double fb, double z_ref, const PoseFeatureOptions& options, PoseKernels kernels,
                   float* values) {
  const int g = options.grid, b = options.border, inner = g - 2 * b;
  std::vector<double> sum(static_cast<size_t>(inner * inner), 0.0);
  std::vector<int> count(sum.size(), 0);
  int inner_measured = 0;
  const double cell = w.side / g, inv_range = 1.0 / options.depth_range_m;
  // Each image column's inner cell column (-1: outside), the same expression per pixel as before.
  std::vector<int> cols(static_cast<size_t>(w.inside.width));
  for (int u = w.inside.x; u < w.inside.x + w.inside.width; ++u) {
    const int col = static_cast<int>((u + 0.5 - w.u0) / cell) - b;
    cols[static_cast<size_t>(u - w.inside.x)] = col >= 0 && col < inner ? col : -1;
  }
  if (kernels == PoseKernels::kReference) {
    // One pixel at a time, each addition through memory.
    for (int v = w.inside.y; v < w.inside.y + w.inside.height; ++v) {
      const int row = static_cast<int>((v + 0.5 - w.v0) / cell) - b;
      if (row < 0 || row >= inner) continue;
      const float* d = disparity.ptr<float>(v);
      const std::uint8_t* m = mask_row(measured, v);
      for (int u = w.inside.x; u < w.inside.x + w.inside.width; ++u) {
        const int col = cols[static_cast<size_t>(u - w.inside.x)];
        if (col < 0 || !measured_at(d, m, u)) continue;
        ++inner_measured;
        const double n =
            std::clamp((fb / static_cast<double>(d[u]) - z_ref) * inv_range, -1.0, 1.0);
        const size_t k =
            static_cast<size_t>(row) * static_cast<size_t>(inner) + static_cast<size_t>(col);
        sum[k] += n;
        ++count[k];
      }
    }
  } else {
    // The runs of image columns in one cell column, each cell's sum kept in a register along its
    // run (the same additions in the same order as one pixel at a time).
    std::vector<int> run_end(cols.size());
    for (size_t i = cols.size(); i-- > 0;) {
      run_end[i] =
          i + 1 < cols.size() && cols[i + 1] == cols[i] ? run_end[i + 1] : static_cast<int>(i) + 1;
    }
    for (int v = w.inside.y; v < w.inside.y + w.inside.height; ++v) {
      const int row = static_cast<int>((v + 0.5 - w.v0) / cell) - b;
      if (row < 0 || row >= inner) continue;
      const float* d = disparity.ptr<float>(v) + w.inside.x;
      const std::uint8_t* m = measured.empty() ? nullptr : mask_row(measured, v) + w.inside.x;
      for (int i = 0; i < w.inside.width;) {
        const int col = cols[static_cast<size_t>(i)], end = run_end[static_cast<size_t>(i)];
        if (col >= 0) {
          const size_t k =
              static_cast<size_t>(row) * static_cast<size_t>(inner) + static_cast<size_t>(col);
          double s = sum[k];
          int c = count[k];
          for (int u = i; u < end; ++u) {
            if (!measured_at(d, m, u)) continue;
            s += std::clamp((fb / static_cast<double>(d[u]) - z_ref) * inv_range, -1.0, 1.0);
            ++c;
          }
          inner_measured += c - count[k];
          sum[k] = s;
          count[k] = c;
        }
        i = end;
      }
    }
  }
  for (size_t k = 0; k < sum.size(); ++k) {
    values[k] = count[k] > 0 ? static_cast<float>(sum[k] / count[k]) : 1.f;
  }
  // Cells outside the image count as not measured (their pixels are part of the window).
  const double expected_pixels = cell * cell * inner * inner;
  return expected_pixels > 0 ? std::min(1.0, inner_measured / expected_pixels) : 0.0;
}

// Background of the window (255): measured pixels deeper than Z_ref + depth_range_m (window
// pixels outside the image are not background), cleaned and grown for the resampled patch.
cv::Mat background_mask(const cv::Mat& disparity, const cv::Mat& measured, const HeadWindow& w,
                        double fb, double z_ref, const PoseFeatureOptions& options) {
  cv::Mat bg(w.rect.size(), CV_8U, cv::Scalar(0));
  const double far = z_ref + options.depth_range_m;
  for (int v = w.inside.y; v < w.inside.y + w.inside.height; ++v) {
    const float* d = disparity.ptr<float>(v);
    const std::uint8_t* m = mask_row(measured, v);
    auto* row = bg.ptr<std::uint8_t>(v - w.rect.y);
    for (int u = w.inside.x; u < w.inside.x + w.inside.width; ++u) {
      if ((m != nullptr && m[u] == 0) || !std::isfinite(d[u])) continue;
      if (d[u] <= 0.f || fb / static_cast<double>(d[u]) > far) row[u - w.rect.x] = 255;
    }
  }
  // A 5 x 5 median cleans the mask of isolated mismatches.
  cv::medianBlur(bg, bg, 5);
  // The patch is resampled at a sub-pixel offset: its pixels next to the background mix in the
  // wall's grey. Two more pixels of background remove them.
  cv::dilate(bg, bg, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5)));
  return bg;
}

// The mirror scores of a grey square (PoseFeatureOptions::symmetry) into values: the axis between
// columns c - 1 and c for c = s / 8 .. 7 s / 8, the pairs (c - 1 - d, c + d), d < s / 4, inside.
void symmetry_scores(const cv::Mat& small, float* values) {
  const int s = small.cols, first = s / 8, last = 7 * s / 8, reach = s / 4;
  const int n = last - first + 1;
  std::vector<double> score(static_cast<size_t>(n), 0.0);
  for (int c = first; c <= last; ++c) {
    double sum = 0.0;
    int count = 0;
    for (int r = s / 8; r < 7 * s / 8; ++r) {
      const std::uint8_t* row = small.ptr<std::uint8_t>(r);
      for (int d = 0; d < reach && c - 1 - d >= 0 && c + d < s; ++d) {
        sum += std::abs(static_cast<int>(row[c - 1 - d]) - static_cast<int>(row[c + d]));
        ++count;
      }
    }
    score[static_cast<size_t>(c - first)] = count > 0 ? sum / count : 0.0;
  }
  double mean = 0.0, var = 0.0;
  for (double v : score) mean += v / n;
  for (double v : score) var += (v - mean) * (v - mean) / n;
  const double inv = var > 1e-12 ? 1.0 / std::sqrt(var) : 0.0;
  for (int i = 0; i < n; ++i) {
    values[i] = static_cast<float>((score[static_cast<size_t>(i)] - mean) * inv);
  }
}

// Beyond the seed: HOG of the grey window resampled to hog_size (and its mirror scores), into
// values.
void intensity_features(const cv::Mat& disparity, const cv::Mat& measured, const cv::Mat& left,
                        const HeadWindow& w, double fb, double z_ref,
                        const PoseFeatureOptions& options, PoseKernels kernels, float* values) {
  // Only the window is converted to grey (border pixels repeated where it leaves the image).
  cv::Mat patch;
  const cv::Point2f centre(static_cast<float>(w.u0 + w.side / 2 - 0.5),
                           static_cast<float>(w.v0 + w.side / 2 - 0.5));
  if (kernels == PoseKernels::kReference) {
    pose_grey_window_reference(left, w.rect.size(), centre, patch);
  } else {
    pose_grey_window(left, w.rect.size(), centre, patch);
  }
  if (options.hog_mask && !options.pixels) {
    const cv::Mat bg = background_mask(disparity, measured, w, fb, z_ref, options);
    patch.setTo(cv::mean(patch, ~bg), bg);
  }
  cv::Mat small;
  const cv::Size small_size(options.hog_size, options.hog_size);
  if (w.side <= options.hog_size) {
    cv::resize(patch, small, small_size, 0, 0, cv::INTER_LINEAR);
  } else if (kernels == PoseKernels::kReference) {
    pose_resize_area_reference(patch, small_size, small);
  } else {
    pose_resize_area(patch, small_size, small);
  }
  if (options.pixels) {
    cv::Mat f;
    small.convertTo(f, CV_32F);
    cv::Scalar mean, sd;
    cv::meanStdDev(f, mean, sd);
    const double inv = sd[0] > 1e-6 ? 1.0 / sd[0] : 0.0;
    f = (f - mean[0]) * inv;
    CV_Assert(f.isContinuous() &&
              static_cast<int>(f.total()) == pose_intensity_feature_count(options));
    std::copy(f.ptr<float>(0), f.ptr<float>(0) + f.total(), values);
    return;
  }
  std::vector<float> hog;
  make_hog(options.hog_size, options.hog_cells).compute(small, hog);
  const int ns = pose_symmetry_feature_count(options);
  CV_Assert(static_cast<int>(hog.size()) + ns == pose_intensity_feature_count(options));
  std::copy(hog.begin(), hog.end(), values);
  if (ns > 0) symmetry_scores(small, values + hog.size());
}

}  // namespace

std::optional<PoseFeatures> extract_pose_features(const cv::Mat& disparity, const cv::Mat& measured,
                                                  const cv::Mat& left, const PoseCamera& camera,
                                                  const cv::Vec3d& center_left,
                                                  const PoseFeatureOptions& options,
                                                  bool with_depth_cells, PoseKernels kernels) {
  options.validate();
  check_inputs(disparity, measured, left, options);
  const std::optional<HeadWindow> w = head_window(disparity.size(), camera, center_left, options);
  if (!w) return std::nullopt;
  const double fb = camera.focal_px * camera.baseline_m;
  const std::optional<double> z_ref = reference_depth(disparity, measured, *w, fb, center_left[2]);
  if (!z_ref) return std::nullopt;
  PoseFeatures out;
  out.values.create(1, pose_feature_count(options), CV_32F);
  auto* values = out.values.ptr<float>(0);
  out.window = w->rect;
  out.reference_depth_m = *z_ref;
  if (with_depth_cells) {
    out.measured_share = depth_cells(disparity, measured, *w, fb, *z_ref, options, kernels, values);
  } else {
    std::fill(values, values + pose_depth_feature_count(options), 0.f);
    out.measured_share = 0.0;
  }
  if (options.intensity)
    intensity_features(disparity, measured, left, *w, fb, *z_ref, options, kernels,
                       values + pose_depth_feature_count(options));
  return out;
}

}  // namespace headloc
