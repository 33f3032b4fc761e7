#include "headloc/head/head_locator.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <mutex>
#include <numeric>
#include <ostream>
#include <random>
#include <string>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

std::string str(double v) { return std::to_string(v); }

// Geometry of the Fig. 7 silhouette as fractions of the window (width 1.2a, height 1.2b with the
// default window_scale): the head ellipse is a wide and 0.8b tall with its top 0.1b below the
// window's top; the neck is 0.5a wide.
struct SilhouetteGeometry {
  double ellipse_cx, ellipse_cy, ellipse_rx,
      ellipse_ry;  // window fractions (x of width, y of height)
  double neck_half_width, neck_top;
};

SilhouetteGeometry silhouette_geometry(const HeadLocatorOptions& o) {
  const double ww = o.window_scale * o.head_width_m, wh = o.window_scale * o.head_height_m;
  const double margin_top = (wh - 0.8 * o.head_height_m) / 2.0 - 0.1 * o.head_height_m;
  SilhouetteGeometry g;
  g.ellipse_cx = 0.5;
  g.ellipse_rx = 0.5 * o.head_width_m / ww;
  g.ellipse_ry = 0.4 * o.head_height_m / wh;
  g.ellipse_cy = (std::max(margin_top, 0.0) + 0.1 * o.head_height_m) / wh + g.ellipse_ry;
  g.neck_half_width = 0.25 * o.head_width_m / ww;
  g.neck_top = g.ellipse_cy + 0.6 * g.ellipse_ry;
  return g;
}

struct Rect {
  int x0, y0, x1, y1;  // half-open, window pixels
};

// The silhouette as bands of constant row runs.
std::vector<Rect> silhouette_rects(int w, int h, const HeadLocatorOptions& o) {
  const SilhouetteGeometry g = silhouette_geometry(o);
  const int band = std::max(1, (h + o.max_model_bands - 1) / o.max_model_bands);
  std::vector<Rect> rects;
  for (int y0 = 0; y0 < h; y0 += band) {
    const int y1 = std::min(h, y0 + band);
    const double yc = (0.5 * (y0 + y1)) / h;  // band middle, window fraction
    double half = 0;                          // half run, window-width fraction
    const double dy = (yc - g.ellipse_cy) / g.ellipse_ry;
    if (std::abs(dy) < 1.0) half = g.ellipse_rx * std::sqrt(1.0 - dy * dy);
    if (yc >= g.neck_top) half = std::max(half, g.neck_half_width);
    if (half <= 0) continue;
    const int x0 = std::clamp(static_cast<int>(std::lround((0.5 - half) * w)), 0, w);
    const int x1 = std::clamp(static_cast<int>(std::lround((0.5 + half) * w)), 0, w);
    if (x1 <= x0) continue;
    if (!rects.empty() && rects.back().x0 == x0 && rects.back().x1 == x1 && rects.back().y1 == y0) {
      rects.back().y1 = y1;
    } else {
      rects.push_back({x0, y0, x1, y1});
    }
  }
  return rects;
}

struct Slice {
  double z = 0, z_near = 0, z_far = 0;  // centre and range, metres
  float d_lo = 0, d_hi = 0;             // disparity range (d_lo, d_hi], full-resolution px
  int w = 0, h = 0;                     // window, grid pixels
  std::vector<Rect> model;              // grid pixels, window-relative
  int model_area = 0;
  int x_min = 0, x_max = 0, y_min = 0, y_max = 0;  // window top-left search range, inclusive
  std::vector<std::uint8_t> admitted;    // geometry LUT over (y - y_min, x - x_min); empty = all
  long long admitted_count = 0;          // ones in admitted
  std::vector<int> row_first, row_last;  // per row: first, last admitted ix (first > last: none)
};

struct Candidate {
  int slice = 0;
  int x = 0, y = 0;  // window top-left, grid pixels
  double score = 0, c = 0, p = 0;
};

// Box sum over [x0, x1) x [y0, y1) of an integral image (CV_32S, (H+1) x (W+1)), clamped.
inline int box_sum(const cv::Mat& integral, int x0, int y0, int x1, int y1, int* area) {
  x0 = std::max(x0, 0);
  y0 = std::max(y0, 0);
  x1 = std::min(x1, integral.cols - 1);
  y1 = std::min(y1, integral.rows - 1);
  if (x1 <= x0 || y1 <= y0) {
    *area = 0;
    return 0;
  }
  *area = (x1 - x0) * (y1 - y0);
  const int* r0 = integral.ptr<int>(y0);
  const int* r1 = integral.ptr<int>(y1);
  return r1[x1] - r1[x0] - r0[x1] + r0[x0];
}

double pearson_binary(double s_i, double s_m, double s_im, double n) {
  if (n <= 0) return 0.0;
  const double var_i = s_i - s_i * s_i / n, var_m = s_m - s_m * s_m / n;
  if (var_i <= 1e-9 || var_m <= 1e-9) return 0.0;
  return (s_im - s_i * s_m / n) / std::sqrt(var_i * var_m);
}

// C of the window at (x, y) (top-left, may leave the image: only its in-image part counts) from
// the integral image of the binary slice (values 0 / unit), given S_I and the in-image area n.
double model_correlation(const cv::Mat& integral, double unit, const std::vector<Rect>& model,
                         int x, int y, double s_i, int n) {
  double s_im = 0, s_m = 0;
  for (const Rect& r : model) {
    int a = 0;
    s_im += box_sum(integral, x + r.x0, y + r.y0, x + r.x1, y + r.y1, &a);
    s_m += a;
  }
  return pearson_binary(s_i, s_m, s_im / unit, n);
}

bool valid_disparity(float d) { return std::isfinite(d) && d > 0.0f; }

double percentile(std::vector<double>& v, double q) {
  assert(!v.empty());
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

// Solves the 4x4 normal equations A x = b by Gaussian elimination with partial pivoting.
bool solve4(double a[4][4], double b[4], double x[4]) {
  for (int c = 0; c < 4; ++c) {
    int p = c;
    for (int r = c + 1; r < 4; ++r) {
      if (std::abs(a[r][c]) > std::abs(a[p][c])) p = r;
    }
    if (std::abs(a[p][c]) < 1e-12) return false;
    std::swap(a[p], a[c]);
    std::swap(b[p], b[c]);
    for (int r = c + 1; r < 4; ++r) {
      const double f = a[r][c] / a[c][c];
      for (int k = c; k < 4; ++k) a[r][k] -= f * a[c][k];
      b[r] -= f * b[c];
    }
  }
  for (int c = 3; c >= 0; --c) {
    double s = b[c];
    for (int k = c + 1; k < 4; ++k) s -= a[c][k] * x[k];
    x[c] = s / a[c][c];
  }
  return true;
}

double overlap_of_smaller(const cv::Rect& a, const cv::Rect& b) {
  const double inter = (a & b).area();
  const double smaller = std::min(a.area(), b.area());
  return smaller > 0 ? inter / smaller : 0.0;
}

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
            << ", level share " << h.level_share << "}";
}

HeadLocatorOptions HeadLocatorOptions::few_false_heads() {
  HeadLocatorOptions o;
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
  require_option(search_stride >= 1 && search_stride <= 8, "search_stride",
                 std::to_string(search_stride), "1..8");
  require_option(min_fill >= 0 && min_fill <= 1, "min_fill", str(min_fill), "0..1");
  require_option(t >= 0 && t <= 1, "t", str(t), "0..1");
  require_option(score_threshold >= -1 && score_threshold <= 1, "score_threshold",
                 str(score_threshold), "-1..1");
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
  require_option(same_person_radius_m >= 0 && same_person_radius_m <= 1, "same_person_radius_m",
                 str(same_person_radius_m), "0..1");
  require_option(min_head_gap_m >= 0, "min_head_gap_m", str(min_head_gap_m), ">= 0");
  require_option(unreliable_left_px >= 0, "unreliable_left_px", std::to_string(unreliable_left_px),
                 ">= 0");
}

struct HeadLocator::Impl {
  Rig rig;
  HeadLocatorOptions options;
  double f = 0, cx = 0, cy = 0, fb = 0;
  int s = 2;      // subsample
  cv::Size grid;  // search grid size
  SilhouetteGeometry geo{};
  std::vector<Slice> slices;  // far to near
  long long admitted = 0, positions = 0;
  mutable std::mutex cascade_mutex;
  mutable cv::CascadeClassifier cascade;
  bool use_cascade = false;

  void build_slices() {
    const HeadLocatorOptions& o = options;
    slices.clear();
    for (double z = o.max_depth_m; z >= o.min_depth_m - 1e-9; z -= o.slice_step_m) {
      const double head_px = f * o.head_width_m / z;
      if (head_px < o.min_head_px || head_px > o.max_head_px) continue;  // eq. 5
      Slice sl;
      sl.z = z;
      sl.z_near = std::max(z - o.slice_thickness_m / 2, 0.05);
      sl.z_far = z + o.slice_thickness_m / 2;
      sl.d_lo = static_cast<float>(fb / sl.z_far);
      sl.d_hi = static_cast<float>(fb / sl.z_near);
      sl.w =
          std::max(3, static_cast<int>(std::lround(f * o.window_scale * o.head_width_m / z / s)));
      sl.h =
          std::max(3, static_cast<int>(std::lround(f * o.window_scale * o.head_height_m / z / s)));
      sl.model = silhouette_rects(sl.w, sl.h, o);
      sl.model_area = 0;
      for (const Rect& r : sl.model) sl.model_area += (r.x1 - r.x0) * (r.y1 - r.y0);
      // Windows may leave the image by a quarter of their width at the sides and by the neck part
      // (below the head ellipse) at the bottom, so heads at the borders are still found.
      sl.x_min = -sl.w / 4;
      sl.x_max = grid.width - sl.w + sl.w / 4;
      sl.y_min = -static_cast<int>(std::lround((geo.ellipse_cy - geo.ellipse_ry) * sl.h));
      sl.y_max =
          grid.height - static_cast<int>(std::lround((geo.ellipse_cy + geo.ellipse_ry) * sl.h));
      if (sl.x_max < sl.x_min || sl.y_max < sl.y_min) continue;
      slices.push_back(std::move(sl));
    }
  }

  // Eq. 4 as a look-up table: admitted[(y, x)] if the head centre of the window at (x, y) lies
  // between the height bounds for some depth of the slice.
  void build_geometry(const cv::Vec4d& plane) {
    admitted = positions = 0;
    const HeadLocatorOptions& o = options;
    for (Slice& sl : slices) {
      const int nx = sl.x_max - sl.x_min + 1, ny = sl.y_max - sl.y_min + 1;
      sl.admitted.assign(static_cast<size_t>(nx) * static_cast<size_t>(ny), 0);
      sl.admitted_count = 0;
      sl.row_first.assign(static_cast<size_t>(ny), nx);
      sl.row_last.assign(static_cast<size_t>(ny), -1);
      for (int iy = 0; iy < ny; ++iy) {
        const double v = ((sl.y_min + iy) + geo.ellipse_cy * sl.h) * s;
        const double q = plane[1] * (v - cy) / f + plane[2];
        for (int ix = 0; ix < nx; ++ix) {
          const double u = ((sl.x_min + ix) + geo.ellipse_cx * sl.w) * s;
          const double ray = plane[0] * (u - cx) / f + q;  // n . (x/z, y/z, 1)
          const double h_near = sl.z_near * ray + plane[3], h_far = sl.z_far * ray + plane[3];
          const bool ok = std::max(h_near, h_far) >= o.min_head_height_m &&
                          std::min(h_near, h_far) <= o.max_head_height_m;
          sl.admitted[static_cast<size_t>(iy) * static_cast<size_t>(nx) + static_cast<size_t>(ix)] =
              ok ? 1 : 0;
          sl.admitted_count += ok ? 1 : 0;
          if (ok) {
            sl.row_first[static_cast<size_t>(iy)] =
                std::min(sl.row_first[static_cast<size_t>(iy)], ix);
            sl.row_last[static_cast<size_t>(iy)] = ix;
          }
        }
      }
      admitted += sl.admitted_count;
      positions += static_cast<long long>(nx) * ny;
    }
  }

  void clear_geometry() {
    for (Slice& sl : slices) sl.admitted.clear();
  }
};

HeadLocator::HeadLocator(const Rig& rig, const HeadLocatorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.validate();
  rig.validate();
  Impl& m = *impl_;
  m.rig = rig;
  m.options = options;
  m.f = rig.focal_px();
  m.cx = rig.principal_point().x;
  m.cy = rig.principal_point().y;
  m.fb = m.f * rig.baseline_m();
  m.s = options.search_subsample;
  m.grid = cv::Size(rig.image_size.width / m.s, rig.image_size.height / m.s);
  m.geo = silhouette_geometry(options);
  m.build_slices();
  if (rig.floor_plane && options.use_geometry) m.build_geometry(*rig.floor_plane);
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

HeadLocatorResult HeadLocator::locate(const cv::Mat& left_bgr, const cv::Mat& disparity,
                                      const cv::Mat& skin, const cv::Mat& right_bgr) const {
  const Impl& m = *impl_;
  const HeadLocatorOptions& o = m.options;
  Stopwatch total, watch;
  HeadLocatorResult result;
  require_image_size(m.rig, left_bgr.size(), "the left image");
  require_image_size(m.rig, disparity.size(), "the disparity");
  require_image_size(m.rig, skin.size(), "the skin mask");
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

  // Floor plane: the rig's, or fitted (then the geometry table is built for this frame).
  std::vector<Slice> frame_slices;
  const std::vector<Slice>* slices = &m.slices;
  if (m.rig.floor_plane) {
    result.floor_plane = m.rig.floor_plane;
  } else if (o.estimate_floor) {
    result.floor_plane = fit_floor_plane(m.rig, disparity);
  }
  result.floor_known = result.floor_plane.has_value();
  if (o.use_geometry && !m.rig.floor_plane && result.floor_plane) {
    Impl tmp;  // a private copy of the slices with this frame's table
    tmp.options = o;
    tmp.f = m.f;
    tmp.cx = m.cx;
    tmp.cy = m.cy;
    tmp.s = m.s;
    tmp.geo = m.geo;
    tmp.slices = m.slices;
    tmp.build_geometry(*result.floor_plane);
    frame_slices = std::move(tmp.slices);
    slices = &frame_slices;
  }

  // Grid images: subsampled skin (0/1) and disparity.
  const int s = m.s;
  cv::Mat skin_g(m.grid, CV_8UC1), disp_g(m.grid, CV_32FC1);
  for (int y = 0; y < m.grid.height; ++y) {
    const std::uint8_t* sk = skin.ptr<std::uint8_t>(y * s);
    const float* d = disparity.ptr<float>(y * s);
    std::uint8_t* so = skin_g.ptr<std::uint8_t>(y);
    float* dout = disp_g.ptr<float>(y);
    for (int x = 0; x < m.grid.width; ++x) {
      so[x] = sk[x * s] ? 1 : 0;
      const float dv = d[x * s];
      dout[x] = valid_disparity(dv) ? dv : 0.0f;
    }
  }
  // Skin-filtered disparity: 0 where not skin.
  cv::Mat skin_disp;
  disp_g.copyTo(skin_disp);
  if (o.skin_filtered_shape) {
    // The seed's skin-filtered depth, with the skin mask grown so that the whole head around the
    // face (hair, ears, a turned head's side) keeps its depth.
    cv::Mat keep;
    const int r = static_cast<int>(std::lround(o.skin_filter_dilation_px / s));
    if (r > 0) {
      cv::dilate(skin_g, keep, cv::getStructuringElement(cv::MORPH_RECT, {2 * r + 1, 2 * r + 1}));
    } else {
      keep = skin_g;
    }
    skin_disp.setTo(0.0f, keep == 0);
  }
  cv::Mat skin_integral;
  cv::integral(skin_g, skin_integral, CV_32S);
  result.timing.prepare_ms = watch.elapsed_ms();
  watch.restart();

  // Search every slice, far to near.
  std::vector<Candidate> cands;
  cv::Mat slice_mask, slice_integral, score_map;
  for (size_t k = 0; k < slices->size(); ++k) {
    const Slice& sl = (*slices)[k];
    cv::inRange(skin_disp, std::nextafter(sl.d_lo, 1e9f), sl.d_hi, slice_mask);
    const int positions = (sl.x_max - sl.x_min + 1) * (sl.y_max - sl.y_min + 1);
    result.windows_total += positions;
    result.windows_in_geometry += sl.admitted.empty() ? positions : sl.admitted_count;
    const double min_pixels = std::max(1.0, o.min_fill * sl.model_area);
    // Only windows that overlap the slice's pixels can pass the fill test.
    const cv::Rect bbox = cv::boundingRect(slice_mask);
    if (bbox.area() < min_pixels) continue;
    ++result.slices_searched;
    cv::integral(slice_mask, slice_integral, CV_32S);  // slice_mask is 0/255
    const int nx = sl.x_max - sl.x_min + 1, ny = sl.y_max - sl.y_min + 1;
    score_map.create(ny, nx, CV_32FC1);
    score_map.setTo(-2.0f);
    const int ix0 = std::max(0, bbox.x - sl.w + 1 - sl.x_min);
    const int ix1 = std::min(nx - 1, bbox.br().x - 1 - sl.x_min);
    const int iy0 = std::max(0, bbox.y - sl.h + 1 - sl.y_min);
    const int iy1 = std::min(ny - 1, bbox.br().y - 1 - sl.y_min);
    const int last_col = slice_integral.cols - 1;
    for (int iy = iy0 - iy0 % o.search_stride; iy <= iy1; iy += o.search_stride) {
      const int y = sl.y_min + iy;
      // The whole band of rows [y, y + h) must hold enough slice pixels.
      int band_area = 0;
      if (box_sum(slice_integral, 0, y, last_col, y + sl.h, &band_area) < 255.0 * min_pixels) {
        continue;
      }
      float* srow = score_map.ptr<float>(iy);
      const std::uint8_t* adm =
          sl.admitted.empty() ? nullptr
                              : &sl.admitted[static_cast<size_t>(iy) * static_cast<size_t>(nx)];
      int row_ix0 = ix0, row_ix1 = ix1;
      if (adm) {
        row_ix0 = std::max(row_ix0, sl.row_first[static_cast<size_t>(iy)]);
        row_ix1 = std::min(row_ix1, sl.row_last[static_cast<size_t>(iy)]);
      }
      for (int ix = row_ix0 - row_ix0 % o.search_stride; ix <= row_ix1; ix += o.search_stride) {
        if (adm && !adm[ix]) continue;
        const int x = sl.x_min + ix;
        int n = 0;
        const double s_i = box_sum(slice_integral, x, y, x + sl.w, y + sl.h, &n) / 255.0;
        if (s_i < min_pixels || n == 0) continue;
        ++result.windows_scored;
        const double c = model_correlation(slice_integral, 255.0, sl.model, x, y, s_i, n);
        int n_skin = 0;
        const double skin_pixels = box_sum(skin_integral, x, y, x + sl.w, y + sl.h, &n_skin);
        const double p = n_skin > 0 ? skin_pixels / n_skin : 0.0;
        srow[ix] = static_cast<float>(o.t * c + (1 - o.t) * p);
      }
    }
    // Local maxima above the threshold.
    const int st = o.search_stride;
    for (int iy = 0; iy < ny; iy += st) {
      const float* srow = score_map.ptr<float>(iy);
      for (int ix = 0; ix < nx; ix += st) {
        const float v = srow[ix];
        if (static_cast<double>(v) < o.score_threshold) continue;
        bool is_max = true;
        for (int dy = -st; dy <= st && is_max; dy += st) {
          for (int dx = -st; dx <= st; dx += st) {
            if ((dx == 0 && dy == 0) || iy + dy < 0 || iy + dy >= ny || ix + dx < 0 ||
                ix + dx >= nx) {
              continue;
            }
            const float w = score_map.at<float>(iy + dy, ix + dx);
            // Ties: the first in scan order wins.
            if (w > v || (w == v && (dy < 0 || (dy == 0 && dx < 0)))) {
              is_max = false;
              break;
            }
          }
        }
        if (!is_max) continue;
        Candidate c;
        c.slice = static_cast<int>(k);
        c.x = sl.x_min + ix;
        c.y = sl.y_min + iy;
        c.score = v;
        cands.push_back(c);
      }
    }
  }
  // Recompute C and P for the candidates (the map holds s only).
  result.timing.search_ms = watch.elapsed_ms();
  watch.restart();

  std::sort(cands.begin(), cands.end(),
            [](const Candidate& a, const Candidate& b) { return a.score > b.score; });
  constexpr size_t kMaxCandidates = 400;
  if (cands.size() > kMaxCandidates) cands.resize(kMaxCandidates);

  const cv::Rect frame(0, 0, disparity.cols, disparity.rows);
  const auto head_box = [&](const Candidate& c) {
    const Slice& sl = (*slices)[static_cast<size_t>(c.slice)];
    const double ex = (c.x + (m.geo.ellipse_cx - m.geo.ellipse_rx) * sl.w) * s;
    const double ey = (c.y + (m.geo.ellipse_cy - m.geo.ellipse_ry) * sl.h) * s;
    return cv::Rect(static_cast<int>(std::lround(ex)), static_cast<int>(std::lround(ey)),
                    static_cast<int>(std::lround(2 * m.geo.ellipse_rx * sl.w * s)),
                    static_cast<int>(std::lround(2 * m.geo.ellipse_ry * sl.h * s)));
  };

  // Plain NMS (no verification), reported as the candidates.
  for (const Candidate& c : cands) {
    const cv::Rect box = head_box(c);
    const double z = (*slices)[static_cast<size_t>(c.slice)].z;
    bool suppressed = false;
    for (const HeadDetection& h : result.candidates) {
      if (overlap_of_smaller(box, h.box) > o.nms_overlap &&
          std::abs(h.center_left[2] - z) < o.slice_thickness_m) {
        suppressed = true;
        break;
      }
    }
    if (suppressed) continue;
    HeadDetection d;
    d.box = box & frame;
    d.score = c.score;
    d.slice = c.slice;
    const cv::Point2d pc = (box.tl() + box.br()) * 0.5;
    d.center_left = cv::Vec3d((pc.x - m.cx) * z / m.f, (pc.y - m.cy) * z / m.f, z);
    result.candidates.push_back(d);
  }

  // Greedy NMS with verification: a candidate is suppressed only by accepted heads.
  std::vector<double> depths;
  std::vector<cv::Point> fit_pixels;
  for (const Candidate& c : cands) {
    const Slice& sl = (*slices)[static_cast<size_t>(c.slice)];
    cv::Rect box = head_box(c);
    bool suppressed = false;
    for (const HeadDetection& h : result.heads) {
      if (overlap_of_smaller(box, h.box) > o.nms_overlap &&
          std::abs(h.center_left[2] - sl.z) < o.slice_thickness_m) {
        suppressed = true;
        break;
      }
    }
    if (suppressed) continue;

    // In-slice pixels (any colour) inside the head ellipse, full resolution; recentred twice.
    cv::Point2d centre = (box.tl() + box.br()) * 0.5;
    const double rx = box.width / 2.0, ry = box.height / 2.0;
    double sum_u = 0, sum_v = 0;
    int count = 0;
    for (int iter = 0; iter < 2; ++iter) {
      sum_u = sum_v = 0;
      count = 0;
      depths.clear();
      const cv::Rect r = cv::Rect(static_cast<int>(centre.x - rx), static_cast<int>(centre.y - ry),
                                  static_cast<int>(2 * rx) + 1, static_cast<int>(2 * ry) + 1) &
                         frame;
      for (int v = r.y; v < r.br().y; ++v) {
        const float* d = disparity.ptr<float>(v);
        const double dv = (v - centre.y) / ry;
        for (int u = r.x; u < r.br().x; ++u) {
          const double du = (u - centre.x) / rx;
          if (du * du + dv * dv > 1.0) continue;
          if (!valid_disparity(d[u]) || d[u] <= sl.d_lo || d[u] > sl.d_hi) continue;
          sum_u += u;
          sum_v += v;
          ++count;
          depths.push_back(m.fb / static_cast<double>(d[u]));
        }
      }
      if (count == 0) break;
      centre = {sum_u / count, sum_v / count};
    }
    const double ellipse_area = 3.14159265 * rx * ry;
    if (count < std::max(12.0, 0.2 * ellipse_area)) {
      ++result.rejections.no_depth;
      continue;
    }
    const double z_surface = percentile(depths, 0.5);
    const double z_centre = z_surface + o.center_depth_offset_m;
    HeadDetection det;
    det.score = c.score;
    det.slice = c.slice;
    det.center_left =
        cv::Vec3d((centre.x - m.cx) * z_centre / m.f, (centre.y - m.cy) * z_centre / m.f, z_centre);
    box = cv::Rect(static_cast<int>(std::lround(centre.x - rx)),
                   static_cast<int>(std::lround(centre.y - ry)), box.width, box.height);
    det.box = box & frame;
    // C and P at the candidate window (recomputed at full resolution is not needed: grid values).
    {
      int n = 0;
      const double sk = box_sum(skin_integral, c.x, c.y, c.x + sl.w, c.y + sl.h, &n);
      det.skin_share = n > 0 ? sk / n : 0.0;
      det.correlation = o.t > 0 ? (c.score - (1 - o.t) * det.skin_share) / o.t : 0.0;
    }
    if (result.floor_plane) {
      const cv::Vec4d& pl = *result.floor_plane;
      det.height_m = pl[0] * det.center_left[0] + pl[1] * det.center_left[1] +
                     pl[2] * det.center_left[2] + pl[3];
    }

    if (o.verify) {
      const double spread = percentile(depths, 0.9) - percentile(depths, 0.1);
      // Relief: least squares d = a0 + a1 du + a2 dv + k rho^2 over rho < 0.85.
      double ata[4][4] = {}, atb[4] = {}, sum_dd = 0;
      int fit_n = 0;
      fit_pixels.clear();
      const double d_surface = m.fb / z_surface;
      const double d_tol = d_surface - m.fb / (z_surface + 0.5 * o.slice_thickness_m);
      for (int v = det.box.y; v < det.box.br().y; ++v) {
        const float* d = disparity.ptr<float>(v);
        const double dv = (v - centre.y) / ry;
        for (int u = det.box.x; u < det.box.br().x; ++u) {
          const double du = (u - centre.x) / rx;
          const double rho2 = du * du + dv * dv;
          if (rho2 <= 0.95 * 0.95) fit_pixels.emplace_back(u, v);
          if (rho2 > 0.85 * 0.85) continue;
          const auto in_surface = [&](int uu, int vv) {
            if (uu < 0 || vv < 0 || uu >= disparity.cols || vv >= disparity.rows) return false;
            const float dd = disparity.at<float>(vv, uu);
            return valid_disparity(dd) && std::abs(static_cast<double>(dd) - d_surface) <= d_tol;
          };
          // Interior pixels only: block matching blurs depth edges over half a block, which
          // would make a flat board look convex.
          const int e = o.relief_edge_margin_px;
          if (!in_surface(u, v) || !in_surface(u - e, v) || !in_surface(u + e, v) ||
              !in_surface(u, v - e) || !in_surface(u, v + e)) {
            continue;
          }
          const double row[4] = {1.0, du, dv, rho2};
          for (int i = 0; i < 4; ++i) {
            for (int j = 0; j < 4; ++j) ata[i][j] += row[i] * row[j];
            atb[i] += row[i] * static_cast<double>(d[u]);
          }
          sum_dd += static_cast<double>(d[u]) * static_cast<double>(d[u]);
          ++fit_n;
        }
      }
      double coef[4] = {0, 0, 0, 0}, atb_copy[4], ata_copy[4][4], e3[4] = {0, 0, 0, 1}, inv3[4];
      std::copy(&atb[0], &atb[0] + 4, &atb_copy[0]);
      std::copy(&ata[0][0], &ata[0][0] + 16, &ata_copy[0][0]);
      const bool fitted = fit_n >= 12 && solve4(ata, atb, coef) && solve4(ata_copy, e3, inv3);
      // Relief from centre to rim (rho = 1): disparity drops by -k there.
      const double relief_px = fitted ? -coef[3] : 0.0;
      det.relief_m = relief_px * z_surface * z_surface / m.fb;
      // Its significance: k over its standard error (residual variance times (A^T A)^-1_33).
      if (fitted) {
        double ssr = sum_dd;
        for (int i = 0; i < 4; ++i) ssr -= coef[i] * atb_copy[i];
        const double sigma2 = std::max(ssr, 0.0) / std::max(1, fit_n - 4);
        const double se = std::sqrt(std::max(sigma2 * inv3[3], 1e-12));
        det.relief_t = relief_px / se;
      }
      det.relief_block_m = det.relief_m;
      det.relief_block_t = det.relief_t;
      // Width: per row of the central band, in-depth pixels within +-0.8 a of the centre.
      const double a_px = m.f * o.head_width_m / z_surface;
      const double expected_px = 0.9 * a_px;
      const double z_tol = 0.15;
      const float d_near = static_cast<float>(m.fb / std::max(z_surface - z_tol, 0.05));
      const float d_far = static_cast<float>(m.fb / (z_surface + z_tol));
      std::vector<double> widths;
      long long side_in[2] = {0, 0}, side_all[2] = {0, 0};
      const int band0 = static_cast<int>(centre.y - 0.2 * ry),
                band1 = static_cast<int>(centre.y + 0.2 * ry);
      for (int v = std::max(band0, 0); v <= std::min(band1, disparity.rows - 1); ++v) {
        const float* d = disparity.ptr<float>(v);
        int wcount = 0;
        const int u0 = std::max(0, static_cast<int>(centre.x - 1.1 * a_px));
        const int u1 = std::min(disparity.cols - 1, static_cast<int>(centre.x + 1.1 * a_px));
        for (int u = u0; u <= u1; ++u) {
          const double off = std::abs(u - centre.x);
          const bool in_depth = valid_disparity(d[u]) && d[u] >= d_far && d[u] <= d_near;
          if (off <= 0.8 * a_px && in_depth) ++wcount;
          if (off >= 0.6 * a_px && u >= o.unreliable_left_px) {
            const int side = u < centre.x ? 0 : 1;
            ++side_all[side];
            side_in[side] += in_depth ? 1 : 0;
          }
        }
        widths.push_back(wcount);
      }
      // Above the head: a head is the top of a person, so the strip above it is background.
      {
        const int gap = std::max(5, static_cast<int>(0.1 * a_px));
        const int v1 = det.box.y - gap, v0 = v1 - std::max(3, static_cast<int>(0.4 * a_px));
        const int u0 = std::max(0, static_cast<int>(centre.x - 0.4 * a_px));
        const int u1 = std::min(disparity.cols - 1, static_cast<int>(centre.x + 0.4 * a_px));
        long long in = 0, all = 0;
        for (int v = std::max(v0, 0); v < std::max(v1, 0); ++v) {
          const float* d = disparity.ptr<float>(v);
          for (int u = u0; u <= u1; ++u) {
            ++all;
            // Anything not farther than the head counts (the body below a false candidate on
            // the chest is nearer: the camera looks down).
            in += valid_disparity(d[u]) && d[u] >= d_far ? 1 : 0;
          }
        }
        det.above_fill = all > 0 ? static_cast<double>(in) / static_cast<double>(all) : 0.0;
      }
      // Below the head: a head sits on shoulders. Where they would be, 0.30..0.55 m under the
      // head's front surface along the floor's up direction (the camera's -y without a floor),
      // +-0.22 m wide, the strip holds the body (at most body_depth_tolerance_m farther) or
      // something nearer that hides it; a face on a board in the air has the room behind it.
      const cv::Vec3d up = result.floor_plane
                               ? cv::Vec3d((*result.floor_plane)[0], (*result.floor_plane)[1],
                                           (*result.floor_plane)[2])
                               : cv::Vec3d(0, -1, 0);
      {
        const cv::Vec3d front((centre.x - m.cx) * z_surface / m.f,
                              (centre.y - m.cy) * z_surface / m.f, z_surface);
        const cv::Vec3d top = front - 0.30 * up, bottom = front - 0.55 * up;
        if (top[2] > 0.05 && bottom[2] > 0.05) {
          const auto row_of = [&](const cv::Vec3d& p) { return m.cy + m.f * p[1] / p[2]; };
          const auto col_of = [&](const cv::Vec3d& p) { return m.cx + m.f * p[0] / p[2]; };
          const int v0 = static_cast<int>(std::lround(std::min(row_of(top), row_of(bottom))));
          const int v1 = static_cast<int>(std::lround(std::max(row_of(top), row_of(bottom))));
          const double half_px = m.f * 0.22 / std::max(top[2], bottom[2]);
          const double uc = 0.5 * (col_of(top) + col_of(bottom));
          const int u0 = static_cast<int>(std::lround(uc - half_px));
          const int u1 = static_cast<int>(std::lround(uc + half_px));
          const float d_body =
              static_cast<float>(m.fb / (std::max(top[2], bottom[2]) + o.body_depth_tolerance_m));
          // The whole strip counts; only its measured in-image part is read.
          const long long all = static_cast<long long>(v1 - v0 + 1) * (u1 - u0 + 1);
          long long in = 0, valid = 0;
          const int ua = std::max({u0, 0, o.unreliable_left_px});
          const int ub = std::min(u1, disparity.cols - 1);
          for (int v = std::max(v0, 0); v <= std::min(v1, disparity.rows - 1); ++v) {
            const float* d = disparity.ptr<float>(v);
            for (int u = ua; u <= ub; ++u) {
              if (!valid_disparity(d[u])) continue;
              ++valid;
              in += d[u] >= d_body ? 1 : 0;
            }
          }
          // Mostly outside the image or unmeasured: unknown, not evidence against a head.
          if (all > 0 && valid >= all / 3) {
            det.below_fill = static_cast<double>(in) / static_cast<double>(valid);
          }
        }
      }
      // Beside the head at its own height: air. The top of a box, a cabinet or a machine whose
      // corner is head-shaped in depth is a level surface that goes on beside the "head". Over
      // a window 1.1 m wide, from 0.55 m above to 0.15 m below the centre (sampled on a grid of
      // at most about 64 x 41 points), the share of points lying 0.17..0.32 m from the centre
      // horizontally (beyond the head, closer than a neighbour's head) and within -0.10..+0.06 m
      // of its height. Needs the floor.
      if (result.floor_plane) {
        const cv::Vec3d c3 = det.center_left;
        const double px_per_m = m.f / z_surface;
        const int u0 = static_cast<int>(centre.x - 0.55 * px_per_m);
        const int u1 = static_cast<int>(centre.x + 0.55 * px_per_m);
        const int v0 = static_cast<int>(centre.y - 0.55 * px_per_m);
        const int v1 = static_cast<int>(centre.y + 0.15 * px_per_m);
        const int step = std::max(2, (u1 - u0) / 64);
        long long level = 0, all = 0;
        for (int v = v0; v <= v1; v += step) {
          const float* d = v >= 0 && v < disparity.rows ? disparity.ptr<float>(v) : nullptr;
          for (int u = u0; u <= u1; u += step) {
            ++all;
            if (d == nullptr || u < std::max(0, o.unreliable_left_px) || u >= disparity.cols ||
                !valid_disparity(d[u])) {
              continue;
            }
            const double z = m.fb / static_cast<double>(d[u]);
            const cv::Vec3d q = cv::Vec3d((u - m.cx) * z / m.f, (v - m.cy) * z / m.f, z) - c3;
            const double rise = q.dot(up);
            const double r = cv::norm(q - rise * up);
            level += r >= 0.17 && r <= 0.32 && rise > -0.10 && rise < 0.06 ? 1 : 0;
          }
        }
        det.level_share = all > 0 ? static_cast<double>(level) / static_cast<double>(all) : 0.0;
      }
      det.width_ratio = widths.empty() ? 0.0 : percentile(widths, 0.5) / expected_px;
      // The fuller of the two sides (a box corner or a poster edge has one full side).
      for (int side = 0; side < 2; ++side) {
        if (side_all[side] > 0) {
          det.side_fill = std::max(det.side_fill, static_cast<double>(side_in[side]) /
                                                      static_cast<double>(side_all[side]));
        }
      }

      const auto reject = [&](int& counter, const char* why) {
        ++counter;
        if (o.keep_rejected) {
          det.rejected_by = why;
          result.rejected.push_back(det);
        }
      };
      if (det.correlation < o.min_correlation || det.skin_share > o.max_skin_share ||
          det.skin_share < o.min_skin_share) {
        reject(result.rejections.score, "score");
        continue;
      }
      if (det.width_ratio < o.min_width_ratio || det.width_ratio > o.max_width_ratio) {
        reject(result.rejections.size, "size");
        continue;
      }
      if (det.side_fill > o.max_side_fill) {
        reject(result.rejections.on_surface, "on surface");
        continue;
      }
      if (det.below_fill < o.min_below_fill) {
        reject(result.rejections.no_body, "no body");
        continue;
      }
      if (det.above_fill > o.max_above_fill) {
        reject(result.rejections.covered, "covered");
        continue;
      }
      if (result.floor_plane &&
          (det.height_m < o.min_head_height_m || det.height_m > o.max_head_height_m)) {
        reject(result.rejections.height, "height");
        continue;
      }
      if (det.level_share > o.max_level_share) {
        reject(result.rejections.level, "beside a level surface");
        continue;
      }
      // The relief last: the photometric fit is the costliest test.
      if (fitted && o.photometric_relief && !right_bgr.empty()) {
        const SurfaceFit sf = fit_disparity_surface(left_bgr, right_bgr, fit_pixels, centre, rx, ry,
                                                    coef, o.surface_fit);
        if (sf.ok) {
          det.relief_m = -sf.coef[3] * z_surface * z_surface / m.fb;
          det.relief_t = -sf.coef[3] / sf.k_se;
          det.relief_se_m = sf.k_se * z_surface * z_surface / m.fb;
          det.relief_photometric = true;
        }
      }
      if (!fitted || !relief_is_convex(det, o)) {
        reject(result.rejections.flat, "flat");
        continue;
      }
      if (det.relief_m > o.max_relief_m || spread > o.max_depth_spread_m) {
        reject(result.rejections.too_deep, "too deep");
        continue;
      }
      bool inside = false;
      for (const HeadDetection& h : result.heads) {
        const cv::Point pc(static_cast<int>(centre.x), static_cast<int>(centre.y));
        if (h.box.contains(pc) && std::abs(h.center_left[2] - det.center_left[2]) < 0.3) {
          inside = true;
          break;
        }
      }
      if (inside) {
        reject(result.rejections.inside, "inside");
        continue;
      }
    }
    if (m.use_cascade) {
      const cv::Rect roi = cv::Rect(det.box.x - det.box.width / 4, det.box.y - det.box.height / 6,
                                    det.box.width * 3 / 2, det.box.height * 4 / 3) &
                           frame;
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
      {
        std::lock_guard<std::mutex> lock(m.cascade_mutex);
        m.cascade.detectMultiScale(
            grey, faces, 1.1, 3, 0,
            cv::Size(static_cast<int>(0.35 * grey.cols), static_cast<int>(0.35 * grey.cols)));
      }
      det.haar_confirmed = !faces.empty();
      if (!det.haar_confirmed) {
        ++result.rejections.haar;
        continue;
      }
    }
    result.heads.push_back(det);
  }
  if (o.verify && result.floor_plane && o.same_person_radius_m > 0) {
    const std::vector<HeadDetection> dropped =
        drop_lower_heads_of_same_person(result.heads, *result.floor_plane, o);
    result.rejections.below += static_cast<int>(dropped.size());
    if (o.keep_rejected)
      result.rejected.insert(result.rejected.end(), dropped.begin(), dropped.end());
  }
  result.timing.verify_ms = watch.elapsed_ms();
  result.timing.total_ms = total.elapsed_ms();
  return result;
}

std::optional<cv::Vec4d> fit_floor_plane(const Rig& rig, const cv::Mat& disparity,
                                         double tolerance_m, double max_tilt_rad, unsigned seed) {
  if (disparity.empty() || disparity.type() != CV_32FC1) return std::nullopt;
  const double f = rig.focal_px(), cx = rig.principal_point().x, cy = rig.principal_point().y;
  const double fb = f * rig.baseline_m();
  std::vector<cv::Vec3d> pts;
  for (int v = 4; v < disparity.rows; v += 8) {
    const float* d = disparity.ptr<float>(v);
    for (int u = 4; u < disparity.cols; u += 8) {
      if (!valid_disparity(d[u])) continue;
      const double z = fb / static_cast<double>(d[u]);
      if (z > 30) continue;
      pts.emplace_back((u - cx) * z / f, (v - cy) * z / f, z);
    }
  }
  if (pts.size() < 50) return std::nullopt;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, pts.size() - 1);
  const double min_up = std::cos(max_tilt_rad);
  size_t best_inliers = 0;
  cv::Vec4d best;
  for (int it = 0; it < 300; ++it) {
    const cv::Vec3d& a = pts[pick(rng)];
    const cv::Vec3d& b = pts[pick(rng)];
    const cv::Vec3d& c = pts[pick(rng)];
    cv::Vec3d n = (b - a).cross(c - a);
    const double len = cv::norm(n);
    if (len < 1e-9) continue;
    n /= len;
    if (n[1] > 0) n = -n;  // up is -y for a camera that is not upside down
    if (-n[1] < min_up) continue;
    const double dd = -n.dot(a);
    if (dd <= 0) continue;  // the camera must be above it
    size_t inliers = 0;
    for (const cv::Vec3d& p : pts) inliers += std::abs(n.dot(p) + dd) < tolerance_m ? 1 : 0;
    if (inliers > best_inliers) {
      best_inliers = inliers;
      best = cv::Vec4d(n[0], n[1], n[2], dd);
    }
  }
  if (best_inliers < std::max<size_t>(50, pts.size() / 10)) return std::nullopt;
  // Least-squares refinement on the inliers (smallest eigenvector of the scatter).
  cv::Vec3d mean(0, 0, 0);
  std::vector<cv::Vec3d> in;
  const cv::Vec3d n0(best[0], best[1], best[2]);
  for (const cv::Vec3d& p : pts) {
    if (std::abs(n0.dot(p) + best[3]) < tolerance_m) in.push_back(p);
  }
  for (const cv::Vec3d& p : in) mean += p;
  mean /= static_cast<double>(in.size());
  cv::Matx33d scatter = cv::Matx33d::zeros();
  for (const cv::Vec3d& p : in) {
    const cv::Vec3d q = p - mean;
    scatter += q * q.t();
  }
  cv::Mat evals, evecs;
  cv::eigen(cv::Mat(scatter), evals, evecs);
  cv::Vec3d n(evecs.at<double>(2, 0), evecs.at<double>(2, 1), evecs.at<double>(2, 2));
  if (n[1] > 0) n = -n;
  return cv::Vec4d(n[0], n[1], n[2], -n.dot(mean));
}

cv::Mat head_silhouette(int width, int height, const HeadLocatorOptions& options) {
  cv::Mat m = cv::Mat::zeros(height, width, CV_8UC1);
  for (const Rect& r : silhouette_rects(width, height, options)) {
    m(cv::Rect(r.x0, r.y0, r.x1 - r.x0, r.y1 - r.y0)).setTo(1);
  }
  return m;
}

double integral_correlation(const cv::Mat& slice, int x, int y, int width, int height,
                            const HeadLocatorOptions& options) {
  assert(slice.type() == CV_8UC1);
  cv::Mat integral;
  cv::integral(slice != 0, integral, CV_32S);  // 0 / 255
  int n = 0;
  const double s_i = box_sum(integral, x, y, x + width, y + height, &n) / 255.0;
  return model_correlation(integral, 255.0, silhouette_rects(width, height, options), x, y, s_i, n);
}

double reference_correlation(const cv::Mat& slice_window, const cv::Mat& model) {
  assert(slice_window.size() == model.size());
  double s_i = 0, s_m = 0, s_im = 0, s_ii = 0, s_mm = 0;
  const double n = static_cast<double>(model.total());
  for (int y = 0; y < model.rows; ++y) {
    for (int x = 0; x < model.cols; ++x) {
      const double i = slice_window.at<std::uint8_t>(y, x) ? 1.0 : 0.0;
      const double mm = model.at<std::uint8_t>(y, x) ? 1.0 : 0.0;
      s_i += i;
      s_m += mm;
      s_im += i * mm;
      s_ii += i * i;
      s_mm += mm * mm;
    }
  }
  const double var_i = s_ii - s_i * s_i / n, var_m = s_mm - s_m * s_m / n;
  if (var_i <= 1e-9 || var_m <= 1e-9) return 0.0;
  return (s_im - s_i * s_m / n) / std::sqrt(var_i * var_m);
}

}  // namespace headloc
