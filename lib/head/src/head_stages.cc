#include "headloc/head/head_stages.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include <Eigen/Cholesky>
#include <opencv2/imgproc.hpp>

#include "headloc/core/stats.h"
#include "headloc/head/head_kernels.h"

namespace headloc {
namespace {

bool valid_disparity(float d) { return std::isfinite(d) && d > 0.0f; }

double overlap_of_smaller(const cv::Rect& a, const cv::Rect& b) {
  const double inter = (a & b).area();
  const double smaller = std::min(a.area(), b.area());
  return smaller > 0 ? inter / smaller : 0.0;
}

cv::Vec3d up_of(const std::optional<cv::Vec4d>& floor) {
  return floor ? cv::Vec3d((*floor)[0], (*floor)[1], (*floor)[2]) : cv::Vec3d(0, -1, 0);
}

// The score map's value where no window was scored.
constexpr float kUnscored = -2.0f;

// The local maxima >= threshold of a score map sampled every `st` cells (ties: the first in scan
// order wins). scored: the box of the entries that hold a score (positions on the stride grid);
// the others hold kUnscored. Where the threshold is above kUnscored only the box is scanned (the
// entries outside it are below the threshold): the same maxima in the same order as a scan of
// the whole map, which the profile showed to be half of the search's time.

void local_maxima(const cv::Mat& score_map, int st, double threshold, const cv::Rect& scored,
                  const HeadSlice& sl, int index, bool depth_only,
                  std::vector<SearchCandidate>* out) {
  const int nx = score_map.cols, ny = score_map.rows;
  const bool box_only = threshold > static_cast<double>(kUnscored);
  if (box_only && scored.empty()) return;
  const int iy_begin = box_only ? scored.y : 0, iy_end = box_only ? scored.br().y : ny;
  const int ix_begin = box_only ? scored.x : 0, ix_end = box_only ? scored.br().x : nx;
  for (int iy = iy_begin; iy < iy_end; iy += st) {
    const float* srow = score_map.ptr<float>(iy);
    for (int ix = ix_begin; ix < ix_end; ix += st) {
      const float v = srow[ix];
      if (static_cast<double>(v) < threshold) continue;
      bool is_max = true;
      for (int dy = -st; dy <= st && is_max; dy += st) {
        for (int dx = -st; dx <= st; dx += st) {
          if ((dx == 0 && dy == 0) || iy + dy < 0 || iy + dy >= ny || ix + dx < 0 ||
              ix + dx >= nx) {
            continue;
          }
          const float w = score_map.at<float>(iy + dy, ix + dx);
          if (w > v || (w == v && (dy < 0 || (dy == 0 && dx < 0)))) {
            is_max = false;
            break;
          }
        }
      }
      if (is_max)
        out->push_back({index, sl.x_min + ix, sl.y_min + iy, static_cast<double>(v), depth_only});
    }
  }
}

}  // namespace

LocatorCamera LocatorCamera::of(const Rig& rig) {
  LocatorCamera c;
  c.f = rig.focal_px();
  c.cx = rig.principal_point().x;
  c.cy = rig.principal_point().y;
  c.fb = c.f * rig.baseline_m();
  return c;
}

std::vector<HeadSlice> build_slices(const LocatorCamera& cam, cv::Size grid, int s,
                                    const HeadLocatorOptions& o) {
  const SilhouetteGeometry geo = silhouette_geometry(o);
  std::vector<HeadSlice> slices;
  for (double z = o.max_depth_m; z >= o.min_depth_m - 1e-9; z -= o.slice_step_m) {
    const double head_px = cam.f * o.head_width_m / z;
    if (head_px < o.min_head_px || head_px > o.max_head_px) continue;  // eq. 5
    HeadSlice sl;
    sl.z = z;
    sl.z_near = std::max(z - o.slice_thickness_m / 2, 0.05);
    sl.z_far = z + o.slice_thickness_m / 2;
    sl.d_lo = static_cast<float>(cam.fb / sl.z_far);
    sl.d_hi = static_cast<float>(cam.fb / sl.z_near);
    sl.w =
        std::max(3, static_cast<int>(std::lround(cam.f * o.window_scale * o.head_width_m / z / s)));
    sl.h = std::max(
        3, static_cast<int>(std::lround(cam.f * o.window_scale * o.head_height_m / z / s)));
    sl.model = silhouette_rects(sl.w, sl.h, o);
    for (const ModelRect& r : sl.model) sl.model_area += (r.x1 - r.x0) * (r.y1 - r.y0);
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
  return slices;
}

long long build_geometry_tables(std::vector<HeadSlice>& slices, const cv::Vec4d& plane,
                                const LocatorCamera& cam, int s, const HeadLocatorOptions& o) {
  const SilhouetteGeometry geo = silhouette_geometry(o);
  long long admitted = 0;
  for (HeadSlice& sl : slices) {
    const int nx = sl.x_max - sl.x_min + 1, ny = sl.y_max - sl.y_min + 1;
    sl.admitted.assign(static_cast<size_t>(nx) * static_cast<size_t>(ny), 0);
    sl.admitted_count = 0;
    sl.row_first.assign(static_cast<size_t>(ny), nx);
    sl.row_last.assign(static_cast<size_t>(ny), -1);
    for (int iy = 0; iy < ny; ++iy) {
      const double v = ((sl.y_min + iy) + geo.ellipse_cy * sl.h) * s;
      const double q = plane[1] * (v - cam.cy) / cam.f + plane[2];
      std::uint8_t* row = &sl.admitted[static_cast<size_t>(iy) * static_cast<size_t>(nx)];
      for (int ix = 0; ix < nx; ++ix) {
        const double u = ((sl.x_min + ix) + geo.ellipse_cx * sl.w) * s;
        const double ray = plane[0] * (u - cam.cx) / cam.f + q;  // n . (x/z, y/z, 1)
        const double h_near = sl.z_near * ray + plane[3], h_far = sl.z_far * ray + plane[3];
        const bool ok = std::max(h_near, h_far) >= o.min_head_height_m &&
                        std::min(h_near, h_far) <= o.max_head_height_m;
        row[ix] = ok ? 1 : 0;
        if (!ok) continue;
        ++sl.admitted_count;
        sl.row_first[static_cast<size_t>(iy)] = std::min(sl.row_first[static_cast<size_t>(iy)], ix);
        sl.row_last[static_cast<size_t>(iy)] = ix;
      }
    }
    admitted += sl.admitted_count;
  }
  return admitted;
}

GridImages make_grid_images(const cv::Mat& disparity, const cv::Mat& skin, int s,
                            const HeadLocatorOptions& o) {
  const cv::Size grid(disparity.cols / s, disparity.rows / s);
  GridImages g;
  g.skin.create(grid, CV_8UC1);
  g.depth.create(grid, CV_32FC1);
  for (int y = 0; y < grid.height; ++y) {
    const std::uint8_t* sk = skin.ptr<std::uint8_t>(y * s);
    const float* d = disparity.ptr<float>(y * s);
    std::uint8_t* so = g.skin.ptr<std::uint8_t>(y);
    float* dout = g.depth.ptr<float>(y);
    for (int x = 0; x < grid.width; ++x) {
      so[x] = sk[x * s] ? 1 : 0;
      const float dv = d[x * s];
      dout[x] = valid_disparity(dv) ? dv : 0.0f;
    }
  }
  if (o.skin_filtered_shape) {
    // The seed's skin-filtered depth, with the skin mask grown so that the whole head around the
    // face (hair, ears, a turned head's side) keeps its depth. One pass (it was a copy, a
    // compare and a masked setTo: the same values, HeadStages.GridImagesMatchTheOpenCvSteps).
    cv::Mat keep;
    const int r = static_cast<int>(std::lround(o.skin_filter_dilation_px / s));
    if (r > 0) {
      cv::dilate(g.skin, keep, cv::getStructuringElement(cv::MORPH_RECT, {2 * r + 1, 2 * r + 1}));
    } else {
      keep = g.skin;
    }
    g.skin_depth.create(grid, CV_32FC1);
    for (int y = 0; y < grid.height; ++y) {
      const float* __restrict d = g.depth.ptr<float>(y);
      const std::uint8_t* __restrict k = keep.ptr<std::uint8_t>(y);
      float* __restrict out = g.skin_depth.ptr<float>(y);
      for (int x = 0; x < grid.width; ++x) out[x] = k[x] != 0 ? d[x] : 0.0f;
    }
  } else {
    g.depth.copyTo(g.skin_depth);
  }
  cv::integral(g.skin, g.skin_integral, CV_32S);
  g.depth_rows = row_value_ranges(g.depth);
  g.skin_depth_rows = row_value_ranges(g.skin_depth);
  return g;
}

std::vector<cv::Vec2f> row_value_ranges(const cv::Mat& depth_image) {
  CV_Assert(depth_image.type() == CV_32FC1);
  constexpr float kInf = std::numeric_limits<float>::infinity();
  std::vector<cv::Vec2f> ranges(static_cast<size_t>(depth_image.rows));
  for (int y = 0; y < depth_image.rows; ++y) {
    const float* d = depth_image.ptr<float>(y);
    float lo = kInf, hi = -kInf;
    int x = 0;
#if defined(__SSE2__)
    __m128 vlo = _mm_set1_ps(kInf), vhi = _mm_set1_ps(-kInf);
    for (; x + 4 <= depth_image.cols; x += 4) {
      const __m128 v = _mm_loadu_ps(d + x);
      const __m128 ordered = _mm_cmpord_ps(v, v);  // not NaN
      vlo = _mm_min_ps(vlo, _mm_or_ps(_mm_and_ps(ordered, v), _mm_andnot_ps(ordered, vlo)));
      vhi = _mm_max_ps(vhi, _mm_or_ps(_mm_and_ps(ordered, v), _mm_andnot_ps(ordered, vhi)));
    }
    alignas(16) float l4[4], h4[4];
    _mm_store_ps(l4, vlo);
    _mm_store_ps(h4, vhi);
    for (int k = 0; k < 4; ++k) lo = std::min(lo, l4[k]), hi = std::max(hi, h4[k]);
#endif
    for (; x < depth_image.cols; ++x) {
      if (std::isnan(d[x])) continue;
      lo = std::min(lo, d[x]);
      hi = std::max(hi, d[x]);
    }
    ranges[static_cast<size_t>(y)] = {lo, hi};
  }
  return ranges;
}

#if defined(__x86_64__)
namespace {

// slice_mask's comparisons 32 pixels a step (AVX2): the same bytes as the SSE2 loop and the
// scalar tail (both comparisons false for NaN), packed in order; returns the first column left.
__attribute__((target("avx2"))) int slice_mask_row_avx2(const float* __restrict d, int w, float lo,
                                                        float hi, std::uint8_t* __restrict m,
                                                        int* any) {
  const __m256 vlo = _mm256_set1_ps(lo), vhi = _mm256_set1_ps(hi);
  const __m256i order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
  int x = 0, seen = 0;
  for (; x + 32 <= w; x += 32) {
    __m256i b[4];
    for (int k = 0; k < 4; ++k) {
      const __m256 v = _mm256_loadu_ps(d + x + 8 * k);
      b[k] = _mm256_castps_si256(
          _mm256_and_ps(_mm256_cmp_ps(v, vlo, _CMP_GE_OQ), _mm256_cmp_ps(v, vhi, _CMP_LE_OQ)));
    }
    // The packs work within 128-bit lanes: dwords (0..3, 8..11, ...) | (4..7, ...), put back.
    const __m256i bytes = _mm256_permutevar8x32_epi32(
        _mm256_packs_epi16(_mm256_packs_epi32(b[0], b[1]), _mm256_packs_epi32(b[2], b[3])), order);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(m + x), bytes);
    seen |= _mm256_movemask_epi8(bytes);
  }
  *any |= seen;
  return x;
}

bool slice_mask_uses_avx2() {
  static const bool avx2 = __builtin_cpu_supports("avx2");
  return avx2;
}

}  // namespace
#endif

cv::Rect slice_mask(const cv::Mat& depth_image, float d_lo, float d_hi, cv::Mat& mask,
                    const std::vector<cv::Vec2f>* row_ranges) {
#if defined(__x86_64__)
  const bool use_avx2 = slice_mask_uses_avx2();
#endif
  CV_Assert(depth_image.type() == CV_32FC1);
  const int w = depth_image.cols, h = depth_image.rows;
  CV_Assert(!row_ranges || row_ranges->size() == static_cast<size_t>(h));
  mask.create(depth_image.size(), CV_8UC1);
  const float lo = std::nextafter(d_lo, std::numeric_limits<float>::infinity());
  int x0 = w, x1 = -1, y0 = h, y1 = -1;
  for (int y = 0; y < h; ++y) {
    const float* __restrict d = depth_image.ptr<float>(y);
    std::uint8_t* __restrict m = mask.ptr<std::uint8_t>(y);
    if (row_ranges) {
      const cv::Vec2f& r = (*row_ranges)[static_cast<size_t>(y)];
      if (r[1] < lo || r[0] > d_hi) {  // no value of the row in [lo, d_hi]
        std::memset(m, 0, static_cast<size_t>(w));
        continue;
      }
    }
    int any = 0, x = 0;
#if defined(__x86_64__)
    if (use_avx2) x = slice_mask_row_avx2(d, w, lo, d_hi, m, &any);
#endif
#if defined(__SSE2__)
    // 16 pixels a step: both comparisons (false for NaN, as the scalar tail's), packed to bytes.
    const __m128 vlo = _mm_set1_ps(lo), vhi = _mm_set1_ps(d_hi);
    for (; x + 16 <= w; x += 16) {
      __m128i b[4];
      for (int k = 0; k < 4; ++k) {
        const __m128 v = _mm_loadu_ps(d + x + 4 * k);
        b[k] = _mm_castps_si128(_mm_and_ps(_mm_cmpge_ps(v, vlo), _mm_cmple_ps(v, vhi)));
      }
      const __m128i bytes =
          _mm_packs_epi16(_mm_packs_epi32(b[0], b[1]), _mm_packs_epi32(b[2], b[3]));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(m + x), bytes);
      any |= _mm_movemask_epi8(bytes);
    }
#endif
    for (; x < w; ++x) {
      const std::uint8_t v = d[x] >= lo && d[x] <= d_hi ? 255 : 0;
      m[x] = v;
      any |= v;
    }
    if (any == 0) continue;
    y0 = std::min(y0, y);
    y1 = y;
    // Only columns outside the box so far can widen it.
    int a = 0;
    while (a < x0 && m[a] == 0) ++a;
    x0 = std::min(x0, a);
    int b = w - 1;
    while (b > x1 && m[b] == 0) --b;
    x1 = std::max(x1, b);
  }
  if (x1 < 0) return {};
  return {x0, y0, x1 - x0 + 1, y1 - y0 + 1};
}

SliceSearchCounts search_slice(const HeadSlice& sl, int index, const cv::Mat& depth_image,
                               const cv::Mat& skin_integral, const HeadLocatorOptions& o,
                               bool depth_only, std::vector<SearchCandidate>* out,
                               const std::vector<cv::Vec2f>* row_ranges,
                               SliceSearchScratch* scratch) {
  SliceSearchCounts n;
  n.windows_total = sl.positions();
  n.windows_in_geometry = sl.admitted.empty() ? n.windows_total : sl.admitted_count;
  SliceSearchScratch local;
  SliceSearchScratch& buffers = scratch != nullptr ? *scratch : local;
  cv::Mat& mask = buffers.mask;
  cv::Mat& slice_integral = buffers.integral;
  // Only windows that overlap the slice's pixels can pass the fill test.
  const cv::Rect bbox = slice_mask(depth_image, sl.d_lo, sl.d_hi, mask, row_ranges);
  const double min_pixels = std::max(1.0, o.min_fill * sl.model_area);
  if (bbox.area() < min_pixels) return n;
  n.searched = true;
  cv::integral(mask, slice_integral, CV_32S);  // mask is 0/255
  const int nx = sl.x_max - sl.x_min + 1, ny = sl.y_max - sl.y_min + 1, st = o.search_stride;
  const int ix0 = std::max(0, bbox.x - sl.w + 1 - sl.x_min);
  const int ix1 = std::min(nx - 1, bbox.br().x - 1 - sl.x_min);
  const int iy0 = std::max(0, bbox.y - sl.h + 1 - sl.y_min);
  const int iy1 = std::min(ny - 1, bbox.br().y - 1 - sl.y_min);
  const double threshold = depth_only ? o.depth_only_score_threshold : o.score_threshold;
  // kUnscored (below any score) where no window was scored, std::fill on rows (the Scalar
  // constructor's element-wise fill was 14% of the head search; perf, head_bench). Where
  // local_maxima scans only the box of scored windows (the threshold above kUnscored), it reads
  // that box and one stride around it, all inside the windows' range below and one stride
  // around: only that is filled (the whole map was a third of search_slice's time, 55 slices of
  // up to 300 kB a pass).
  buffers.score_map.resize(
      std::max(buffers.score_map.size(), static_cast<size_t>(nx) * static_cast<size_t>(ny)));
  cv::Mat score_map(ny, nx, CV_32FC1, buffers.score_map.data());
  cv::Rect filled(0, 0, nx, ny);
  if (threshold > static_cast<double>(kUnscored)) {
    const int fx0 = ix0 - ix0 % st - st, fy0 = iy0 - iy0 % st - st;
    filled = cv::Rect(fx0, fy0, ix1 + st - fx0 + 1, iy1 + st - fy0 + 1) & filled;
  }
  for (int iy = filled.y; iy < filled.br().y; ++iy) {
    float* row = score_map.ptr<float>(iy);
    std::fill(row + filled.x, row + filled.br().x, kUnscored);
  }
  // The fill test s_i = sum / 255.0 >= min_pixels as a test of the integer sum: s_i grows with
  // the sum (rounding included), so it passes from the least sum that reaches min_pixels on,
  // found with the test itself (most windows fail it; they now skip the division).
  const auto below_fill = [&](int sum) { return sum / 255.0 < min_pixels; };
  int min_sum = static_cast<int>(std::min(std::ceil(min_pixels * 255.0), 2e9));
  while (min_sum > 0 && !below_fill(min_sum - 1)) --min_sum;
  while (below_fill(min_sum)) ++min_sum;
  int scored_x0 = nx, scored_x1 = -1, scored_y0 = ny, scored_y1 = -1;
  const int last_col = slice_integral.cols - 1;
  buffers.band.resize(static_cast<size_t>(slice_integral.cols));
  const InsideModel inside_model = InsideModel::of(sl.model, sl.w, sl.h, slice_integral);
  for (int iy = iy0 - iy0 % st; iy <= iy1; iy += st) {
    const int y = sl.y_min + iy;
    // The whole band of rows [y, y + h) must hold enough slice pixels.
    int band_area = 0;
    if (box_sum(slice_integral, 0, y, last_col, y + sl.h, &band_area) < 255.0 * min_pixels) {
      continue;
    }
    float* srow = score_map.ptr<float>(iy);
    const std::uint8_t* adm = sl.admitted.empty()
                                  ? nullptr
                                  : &sl.admitted[static_cast<size_t>(iy) * static_cast<size_t>(nx)];
    int row_ix0 = ix0, row_ix1 = ix1;
    if (adm) {
      row_ix0 = std::max(row_ix0, sl.row_first[static_cast<size_t>(iy)]);
      row_ix1 = std::min(row_ix1, sl.row_last[static_cast<size_t>(iy)]);
    }
    // The band's column sums: box_sum of a window of this row is band[x1] - band[x0] over its
    // columns clamped to the image (the same integers), its area their width times the band's
    // rows in the image.
    const int band_y0 = std::max(y, 0), band_y1 = std::min(y + sl.h, slice_integral.rows - 1);
    const int band_rows = std::max(0, band_y1 - band_y0);
    {  // the columns this row's windows read
      const int c_first = std::clamp(sl.x_min + row_ix0 - row_ix0 % st, 0, last_col);
      const int c_last = std::clamp(sl.x_min + row_ix1 + sl.w, 0, last_col);
      const int* __restrict r0 = slice_integral.ptr<int>(band_y0);
      const int* __restrict r1 = slice_integral.ptr<int>(std::max(band_y0, band_y1));
      int* __restrict b = buffers.band.data();
      for (int c = c_first; c <= c_last; ++c) b[c] = r1[c] - r0[c];
    }
    const int* band = buffers.band.data();
    for (int ix = row_ix0 - row_ix0 % st; ix <= row_ix1; ix += st) {
      if (adm && !adm[ix]) continue;
      const int x = sl.x_min + ix;
      const int wx0 = std::max(x, 0), wx1 = std::min(x + sl.w, last_col);
      const int area = wx1 > wx0 ? (wx1 - wx0) * band_rows : 0;
      if (area == 0) continue;
      const int slice_sum = band[wx1] - band[wx0];
      if (slice_sum < min_sum) continue;  // s_i < min_pixels: the fill test
      const double s_i = slice_sum / 255.0;
      int n_skin = 0;
      const double skin_pixels = box_sum(skin_integral, x, y, x + sl.w, y + sl.h, &n_skin);
      const double p = n_skin > 0 ? skin_pixels / n_skin : 0.0;
      // The depth-only pass is for windows without skin; the others the skin pass searched.
      if (depth_only && p > o.depth_only_max_skin_share) continue;
      ++n.windows_scored;
      // Inside the image (most windows): the sums without clamping (silhouette.h).
      const bool inside =
          x >= 0 && y >= 0 && x + sl.w <= last_col && y + sl.h <= slice_integral.rows - 1;
      const double c =
          inside ? model_correlation_inside(slice_integral, 255.0, inside_model, x, y, s_i)
                 : model_correlation(slice_integral, 255.0, sl.model, x, y, s_i, area);
      srow[ix] = static_cast<float>(o.t * c + (1 - o.t) * p);
      scored_x0 = std::min(scored_x0, ix), scored_x1 = std::max(scored_x1, ix);
      scored_y0 = std::min(scored_y0, iy), scored_y1 = std::max(scored_y1, iy);
    }
  }
  const cv::Rect scored = scored_x1 < 0 ? cv::Rect()
                                        : cv::Rect(scored_x0, scored_y0, scored_x1 - scored_x0 + 1,
                                                   scored_y1 - scored_y0 + 1);
  local_maxima(score_map, st, threshold, scored, sl, index, depth_only, out);
  return n;
}

cv::Rect candidate_box(const SearchCandidate& c, const HeadSlice& sl, const SilhouetteGeometry& geo,
                       int s) {
  const double ex = (c.x + (geo.ellipse_cx - geo.ellipse_rx) * sl.w) * s;
  const double ey = (c.y + (geo.ellipse_cy - geo.ellipse_ry) * sl.h) * s;
  return cv::Rect(static_cast<int>(std::lround(ex)), static_cast<int>(std::lround(ey)),
                  static_cast<int>(std::lround(2 * geo.ellipse_rx * sl.w * s)),
                  static_cast<int>(std::lround(2 * geo.ellipse_ry * sl.h * s)));
}

bool overlaps_kept(const cv::Rect& box, double z, const std::vector<HeadDetection>& kept,
                   const HeadLocatorOptions& o) {
  return std::any_of(kept.begin(), kept.end(), [&](const HeadDetection& h) {
    return overlap_of_smaller(box, h.box) > o.nms_overlap &&
           std::abs(h.center_left[2] - z) < o.slice_thickness_m;
  });
}

// The ellipse's box moved to the measured centre (the size of the candidate's box).
cv::Rect head_box_of(const MeasureInput& in, const cv::Rect& box, const HeadMeasurements& m) {
  const cv::Rect frame(0, 0, in.disparity.cols, in.disparity.rows);
  return cv::Rect(static_cast<int>(std::lround(m.centre.x - m.rx)),
                  static_cast<int>(std::lround(m.centre.y - m.ry)), box.width, box.height) &
         frame;
}

cv::Rect visible_region(const MeasureInput& in, double d_max) {
  // The unreliable left columns (unreliable_left_px, the whole search range) are not cut off: the
  // engine measures there the disparities up to the column's own index, so a near head's pixels
  // there are measured ones (leaving them out lost 15 of 346 TRAIN heads, "no window", on the
  // first try). A head of disparity d is seen by the right camera from column d + r on only.
  const cv::Rect image(0, 0, in.disparity.cols, in.disparity.rows);
  if (!in.options.border_centre || !(d_max > 0)) return image;
  const int x0 = std::clamp(static_cast<int>(std::ceil(d_max)) + in.options.matching_radius_px, 0,
                            in.disparity.cols - 1);
  return cv::Rect(x0, 0, in.disparity.cols - x0, in.disparity.rows);
}

namespace {

// The ellipse's share inside the measurable region (1 when it lies inside: not counted then).
double visible_share_of(const HeadMeasurements& m, const cv::Rect& visible) {
  const cv::Rect whole(static_cast<int>(m.centre.x - m.rx), static_cast<int>(m.centre.y - m.ry),
                       static_cast<int>(2 * m.rx) + 1, static_cast<int>(2 * m.ry) + 1);
  if ((whole & visible) == whole) return 1.0;
  double all = 0, seen = 0;
  for (int v = whole.y; v < whole.br().y; ++v) {
    const double dv = (v - m.centre.y) / m.ry;
    for (int u = whole.x; u < whole.br().x; ++u) {
      const double du = (u - m.centre.x) / m.rx;
      if (du * du + dv * dv > 1.0) continue;
      ++all;
      seen += visible.contains(cv::Point(u, v)) ? 1 : 0;
    }
  }
  return all > 0 ? seen / all : 0.0;
}

// A head cut by the left or right border of the measurable region: its in-slice pixels reach
// that border on most rows of the face's band (|v - centre| <= 0.3 ry), so their centroid lies
// inside by the cut part. The far edge is measured instead (per row, the end of the in-slice run
// from the border, holes of unmeasured pixels bridged; their median) and the centre put one half
// axis from it. Only measured pixels are read; the centre may then lie outside the region.
void centre_from_the_far_edge(const MeasureInput& in, const cv::Rect& visible, float d_lo,
                              float d_hi, HeadMeasurements& m) {
  const cv::Mat& disparity = in.disparity;
  const auto in_slice = [&](const float* row, int u) {
    return valid_disparity(row[u]) && row[u] > d_lo && row[u] <= d_hi;
  };
  const int v0 = std::max(visible.y, static_cast<int>(std::ceil(m.centre.y - 0.3 * m.ry)));
  const int v1 =
      std::min(visible.br().y - 1, static_cast<int>(std::floor(m.centre.y + 0.3 * m.ry)));
  for (int side = 0; side < 2; ++side) {  // 0: cut on the left, 1: on the right
    const int border = side == 0 ? visible.x : visible.br().x - 1;
    const int step = side == 0 ? 1 : -1;
    // Only an ellipse within one axis of the border can be cut by it.
    if (std::abs(m.centre.x - border) > 1.0 * m.rx) continue;
    const int limit = static_cast<int>(std::lround(2.2 * m.rx));
    std::vector<double> edges;
    int rows = 0;
    for (int v = v0; v <= v1; ++v) {
      ++rows;
      const float* row = disparity.ptr<float>(v);
      if (!in_slice(row, border) && !in_slice(row, border + step)) continue;
      int last = border, gap = 0;
      for (int k = 0, u = border; k <= limit && u >= visible.x && u < visible.br().x;
           ++k, u += step) {
        if (in_slice(row, u)) {
          last = u;
          gap = 0;
        } else if (!valid_disparity(row[u]) && gap < 3) {
          ++gap;  // a hole inside the head
        } else {
          break;
        }
      }
      edges.push_back(last);
    }
    if (rows == 0 || static_cast<double>(edges.size()) < 0.6 * rows) continue;
    const double edge = median(edges);
    // A run as wide as the whole head is not cut.
    if (std::abs(edge - border) >= 1.8 * m.rx) continue;
    const double cx = edge - step * (m.rx - 0.5);
    // Outwards only: the centroid can only be pulled inwards by the cut.
    if ((cx - m.centre.x) * step < 0) m.centre.x = cx;
    return;
  }
}

// A head cut by the border shows the part of its surface away from its centre (near the rim),
// which lies deeper than the whole visible front: the centre is not center_depth_offset_m
// behind its median depth but less. For an ellipsoid the surface at normalised radius rho lies
// sqrt(1 - rho^2) of the half depth in front of the centre, 2/3 of it on average over the whole
// ellipse: the offset is scaled by the mean of sqrt(1 - rho^2) over the measured pixels, around
// the moved centre, over 2/3.
void centre_offset_of_a_cut_head(const MeasureInput& in, const cv::Rect& visible, float d_lo,
                                 float d_hi, HeadMeasurements& m) {
  const cv::Rect r =
      cv::Rect(static_cast<int>(m.centre.x - m.rx), static_cast<int>(m.centre.y - m.ry),
               static_cast<int>(2 * m.rx) + 1, static_cast<int>(2 * m.ry) + 1) &
      visible;
  double sum = 0;
  int n = 0;
  for (int v = r.y; v < r.br().y; ++v) {
    const float* d = in.disparity.ptr<float>(v);
    const double dv = (v - m.centre.y) / m.ry;
    for (int u = r.x; u < r.br().x; ++u) {
      const double du = (u - m.centre.x) / m.rx, rho2 = du * du + dv * dv;
      if (rho2 > 1.0 || !valid_disparity(d[u]) || d[u] <= d_lo || d[u] > d_hi) continue;
      sum += std::sqrt(1.0 - rho2);
      ++n;
    }
  }
  if (n > 0) m.centre_offset_share = std::clamp(sum / n / (2.0 / 3.0), 0.0, 1.5);
}

}  // namespace

namespace {

// static_cast<int>(std::floor(x)) and std::ceil's, without the library calls (baseline x86-64
// has no rounding instruction): truncation, moved by one for a non-integer on the other side;
// outside +-2^30 and for NaN the library functions themselves.
int floor_int(double x) {
  if (!(std::abs(x) < 1073741824.0)) return static_cast<int>(std::floor(x));
  const int t = static_cast<int>(x);
  return static_cast<double>(t) > x ? t - 1 : t;
}
int ceil_int(double x) {
  if (!(std::abs(x) < 1073741824.0)) return static_cast<int>(std::ceil(x));
  const int t = static_cast<int>(x);
  return static_cast<double>(t) < x ? t + 1 : t;
}

// The columns u of [x0, x1) with du * du + dv2 <= limit, du = (u - cx) / rx, as the per-pixel
// ellipse tests compute it: into [*first, *last]; false when there are none. The test is
// monotone in |u - cx| (rounding to nearest is monotone and symmetric), so they are one interval
// around the column nearest cx; its ends are found from the analytic ones, each checked and moved
// with the per-pixel test itself (a few divisions a row instead of one a pixel).
bool ellipse_row_span(double cx, double rx, double dv2, double limit, int x0, int x1, int* first,
                      int* last) {
  if (x0 >= x1) return false;
  const auto inside = [&](int u) {
    const double du = (u - cx) / rx;
    return du * du + dv2 <= limit;
  };
  const double half = rx * std::sqrt(std::max(0.0, limit - dv2));
  int a = std::clamp(ceil_int(cx - half), x0, x1 - 1);
  if (inside(a)) {  // the usual case: the analytic end is inside, or one off
    while (a > x0 && inside(a - 1)) --a;
  } else {
    // The column of [x0, x1) nearest cx (one of the two around it, clamped) is inside when any
    // is; the span then lies between a and it.
    const double c = std::clamp(cx, static_cast<double>(x0), static_cast<double>(x1 - 1));
    const int c0 = floor_int(c), c1 = std::min(c0 + 1, x1 - 1);
    int p = -1;
    if (inside(c0)) {
      p = c0;
    } else if (inside(c1)) {
      p = c1;
    } else {
      return false;
    }
    a = std::min(a, p);
    if (inside(a)) {
      while (a > x0 && inside(a - 1)) --a;
    } else {
      while (!inside(a)) ++a;  // ends at p at the latest
    }
  }
  // a is inside: the right end lies at or after it.
  int b = std::clamp(floor_int(cx + half), a, x1 - 1);
  if (inside(b)) {
    while (b < x1 - 1 && inside(b + 1)) ++b;
  } else {
    while (!inside(b)) --b;  // ends at a at the latest
  }
  *first = a;
  *last = b;
  return true;
}

// 0-based rank of the nearest-rank q-percentile of n values (percentile() in core/stats.h).
size_t nearest_rank(double q, size_t n) {
  const double nd = static_cast<double>(n);
  const double rank = std::max(1.0, std::ceil(q * nd));
  return static_cast<size_t>(std::min(rank, nd) - 1);
}

// measure_centre with the plain pixel loops (the reference) or the fast ones. The fast loops
// visit each row's ellipse span (ellipse_row_span) and keep the in-slice disparities, as floats,
// instead of their depths: the k-th smallest depth fb / d is fb over the (n - 1 - k)-th smallest
// disparity (fb / d falls with d, and rounding keeps it monotone), so only the order statistics
// that are read are divided out. The same pixels in the same order, the same sums and values.
std::optional<HeadMeasurements> measure_centre_impl(const MeasureInput& in, const cv::Rect& box,
                                                    float d_lo, float d_hi, bool plain) {
  const cv::Mat& disparity = in.disparity;
  HeadMeasurements m;
  m.centre = (box.tl() + box.br()) * 0.5;
  m.rx = box.width / 2.0;
  m.ry = box.height / 2.0;
  // The spans need a proper ellipse (a degenerate one takes the plain loops).
  plain = plain || !(m.rx > 0 && m.ry > 0);
  std::vector<double> depths;
  std::vector<float> disparities;  // the fast loops: the in-slice pixels' disparities
  std::vector<std::uint32_t> scratch;
  // The head's own surface: after the first pass, only pixels from the front of the in-slice
  // depths (their 10th percentile) to centre_front_window_m behind it (0: the whole slice).
  const double window_m = in.options.centre_front_window_m;
  const double fb = in.cam.fb;
  // What can be measured (visible_region: the image, with border_centre the columns the right
  // camera sees at the slice's nearest depth); nothing outside it is read.
  const cv::Rect visible = visible_region(in, static_cast<double>(d_hi));
  for (int iter = 0; iter < 2; ++iter) {
    double sum_u = 0, sum_v = 0;
    if (iter > 0 && window_m > 0 && (plain ? !depths.empty() : !disparities.empty())) {
      double z_front = 0;
      if (plain) {
        z_front = percentile(depths, 0.1);
      } else {
        const size_t n = disparities.size(), k = n - 1 - nearest_rank(0.1, n);
        float front = 0;
        select_positive_ranks(disparities.data(), n, std::max(d_lo, 0.0f), d_hi, &k, 1, &front,
                              scratch);
        z_front = fb / static_cast<double>(front);
      }
      d_lo = std::max(d_lo, static_cast<float>(fb / (z_front + window_m)));
    }
    m.count = 0;
    depths.clear();
    disparities.clear();
    const cv::Rect r =
        cv::Rect(static_cast<int>(m.centre.x - m.rx), static_cast<int>(m.centre.y - m.ry),
                 static_cast<int>(2 * m.rx) + 1, static_cast<int>(2 * m.ry) + 1) &
        visible;
    // The fast loops: integer sums (the double sums of integers are exact: the same values),
    // every visited disparity written and the count advanced by the test (no branch on it).
    long long sum_u_fast = 0, sum_v_fast = 0;
    if (!plain) disparities.resize(static_cast<size_t>(std::max(0, r.area())));
    float* kept = disparities.data();
    for (int v = r.y; v < r.br().y; ++v) {
      const float* d = disparity.ptr<float>(v);
      const double dv = (v - m.centre.y) / m.ry;
      if (plain) {
        for (int u = r.x; u < r.br().x; ++u) {
          const double du = (u - m.centre.x) / m.rx;
          if (du * du + dv * dv > 1.0) continue;
          if (!valid_disparity(d[u]) || d[u] <= d_lo || d[u] > d_hi) continue;
          sum_u += u;
          sum_v += v;
          ++m.count;
          depths.push_back(fb / static_cast<double>(d[u]));
        }
        continue;
      }
      int ua = 0, ub = -1;
      if (!ellipse_row_span(m.centre.x, m.rx, dv * dv, 1.0, r.x, r.br().x, &ua, &ub)) continue;
      int row_count = 0;
      for (int u = ua; u <= ub; ++u) {
        const float x = d[u];
        // valid_disparity(x) && x > d_lo && x <= d_hi
        const int keep = static_cast<int>(std::isfinite(x)) & static_cast<int>(x > 0.0f) &
                         static_cast<int>(x > d_lo) & static_cast<int>(x <= d_hi);
        kept[m.count + row_count] = x;
        row_count += keep;
        sum_u_fast += keep * u;
      }
      m.count += row_count;
      sum_v_fast += static_cast<long long>(row_count) * v;
    }
    if (!plain) {
      disparities.resize(static_cast<size_t>(m.count));
      sum_u = static_cast<double>(sum_u_fast);
      sum_v = static_cast<double>(sum_v_fast);
    }
    if (m.count == 0) break;
    m.centre = {sum_u / m.count, sum_v / m.count};
  }
  if (m.count > 0 && in.options.border_centre) centre_from_the_far_edge(in, visible, d_lo, d_hi, m);
  m.visible_share = in.options.border_centre ? visible_share_of(m, visible) : 1.0;
  // Enough measured pixels in the ellipse's visible part (at least half the ellipse is asked
  // for: a sliver at the border is not a head's worth of evidence either way).
  const double ellipse_area = M_PI * m.rx * m.ry * std::max(m.visible_share, 0.5);
  if (m.count < std::max(12.0, 0.2 * ellipse_area)) return std::nullopt;
  if (plain) {
    m.z_surface = median(depths);
    m.spread_m = percentile(depths, 0.9) - percentile(depths, 0.1);
  } else {
    // Depth ranks k -> disparity ranks n - 1 - k; median() of an even count averages the
    // (n/2 - 1)-th and (n/2)-th smallest depths, lower + upper.
    const size_t n = disparities.size(), mid = n / 2;
    const size_t r10 = n - 1 - nearest_rank(0.1, n), r90 = n - 1 - nearest_rank(0.9, n);
    const size_t r_upper = n - 1 - mid, r_lower = n % 2 == 1 ? r_upper : n - mid;
    const size_t ranks[4] = {r10, r90, r_upper, r_lower};
    float at[4];
    select_positive_ranks(disparities.data(), n, std::max(d_lo, 0.0f), d_hi, ranks, 4, at, scratch);
    const auto depth = [&](int i) { return fb / static_cast<double>(at[i]); };
    const double upper = depth(2);
    m.z_surface = n % 2 == 1 ? upper : 0.5 * (depth(3) + upper);
    m.spread_m = depth(1) - depth(0);
  }
  if (m.visible_share < 1) centre_offset_of_a_cut_head(in, visible, d_lo, d_hi, m);
  return m;
}

}  // namespace

std::optional<HeadMeasurements> measure_centre(const MeasureInput& in, const cv::Rect& box,
                                               float d_lo, float d_hi) {
  return measure_centre_impl(in, box, d_lo, d_hi, false);
}

std::optional<HeadMeasurements> measure_centre_reference(const MeasureInput& in,
                                                         const cv::Rect& box, float d_lo,
                                                         float d_hi) {
  return measure_centre_impl(in, box, d_lo, d_hi, true);
}

namespace {

// The normal equations of the relief fit, d = c0 + c1 du + c2 dv + c3 rho^2, over the interior
// pixels of the surface, and sum d^2 for the residual.
struct ReliefSums {
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Vector4d atb = Eigen::Vector4d::Zero();
  double sum_dd = 0;
  int n = 0;
};

// The surface of the relief fit: measured disparities within half a slice of the face's.
struct ReliefSurface {
  double d_surface = 0, d_tol = 0;
  ReliefSurface(const MeasureInput& in, const HeadMeasurements& m)
      : d_surface(in.cam.fb / m.z_surface),
        d_tol(d_surface - in.cam.fb / (m.z_surface + 0.5 * in.options.slice_thickness_m)) {}
};

// The plain pixel loop (the reference): fit pixels and the interior by rho^2 per pixel, the
// surface test five times per interior pixel.
ReliefSums relief_sums_plain(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m) {
  const cv::Mat& disparity = in.disparity;
  const ReliefSurface sf(in, m);
  const auto in_surface = [&](int uu, int vv) {
    if (uu < 0 || vv < 0 || uu >= disparity.cols || vv >= disparity.rows) return false;
    const float dd = disparity.at<float>(vv, uu);
    return valid_disparity(dd) && std::abs(static_cast<double>(dd) - sf.d_surface) <= sf.d_tol;
  };
  const int e = in.options.relief_edge_margin_px;
  ReliefSums r;
  for (int v = box.y; v < box.br().y; ++v) {
    const float* d = disparity.ptr<float>(v);
    const double dv = (v - m.centre.y) / m.ry;
    for (int u = box.x; u < box.br().x; ++u) {
      const double du = (u - m.centre.x) / m.rx;
      const double rho2 = du * du + dv * dv;
      if (rho2 <= 0.95 * 0.95) m.fit_pixels.emplace_back(u, v);
      if (rho2 > 0.85 * 0.85) continue;
      // Interior pixels only: block matching blurs depth edges over half a block, which would
      // make a flat board look convex.
      if (!in_surface(u, v) || !in_surface(u - e, v) || !in_surface(u + e, v) ||
          !in_surface(u, v - e) || !in_surface(u, v + e)) {
        continue;
      }
      const Eigen::Vector4d row(1.0, du, dv, rho2);
      const double dd = static_cast<double>(d[u]);
      r.ata.noalias() += row * row.transpose();
      r.atb += row * dd;
      r.sum_dd += dd * dd;
      ++r.n;
    }
  }
  return r;
}

// The fast loop: the fit pixels and the interior by row spans (ellipse_row_span), and the surface
// test of each pixel once, from a mask of the box grown by the edge margin; du, dv and rho^2 only
// where all five pass. The same pixels in the same order, the same sums. Needs rx, ry > 0.
ReliefSums relief_sums_fast(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m) {
  const cv::Mat& disparity = in.disparity;
  const ReliefSurface sf(in, m);
  const int e = in.options.relief_edge_margin_px;
  // The surface test over the box grown by e (0 outside the image).
  const int gx = box.x - e, gy = box.y - e, gw = box.width + 2 * e, gh = box.height + 2 * e;
  std::vector<std::uint8_t> surface(static_cast<size_t>(gw) * static_cast<size_t>(gh), 0);
  for (int y = std::max(gy, 0); y < std::min(gy + gh, disparity.rows); ++y) {
    const float* __restrict d = disparity.ptr<float>(y);
    std::uint8_t* __restrict srow = &surface[static_cast<size_t>(y - gy) * static_cast<size_t>(gw)];
    for (int u = std::max(gx, 0); u < std::min(gx + gw, disparity.cols); ++u) {
      const float dd = d[u];
      // valid_disparity(dd) && |dd - d_surface| <= d_tol, without a branch
      srow[u - gx] = static_cast<std::uint8_t>(
          static_cast<int>(std::isfinite(dd)) & static_cast<int>(dd > 0.0f) &
          static_cast<int>(std::abs(static_cast<double>(dd) - sf.d_surface) <= sf.d_tol));
    }
  }
  const auto at = [&](int u, int v) {
    return surface[static_cast<size_t>(v - gy) * static_cast<size_t>(gw) +
                   static_cast<size_t>(u - gx)] != 0;
  };
  m.fit_pixels.reserve(static_cast<size_t>(box.area()));
  // The plain loop's sums in registers (Eigen's outer product kept them in memory, each pixel's
  // adds waiting on the previous stores): the same products row_i row_j added in the same order.
  double a00 = 0, a01 = 0, a02 = 0, a03 = 0, a11 = 0, a12 = 0, a13 = 0, a22 = 0, a23 = 0, a33 = 0,
         b0 = 0, b1 = 0, b2 = 0, b3 = 0;
  ReliefSums r;
  for (int v = box.y; v < box.br().y; ++v) {
    const float* d = disparity.ptr<float>(v);
    const double dv = (v - m.centre.y) / m.ry;
    const double dv2 = dv * dv;
    int fa = 0, fb = -1;
    if (!ellipse_row_span(m.centre.x, m.rx, dv2, 0.95 * 0.95, box.x, box.br().x, &fa, &fb)) {
      continue;  // the interior lies inside the fit span
    }
    for (int u = fa; u <= fb; ++u) m.fit_pixels.emplace_back(u, v);
    int ia = 0, ib = -1;
    if (!ellipse_row_span(m.centre.x, m.rx, dv2, 0.85 * 0.85, box.x, box.br().x, &ia, &ib)) {
      continue;
    }
    for (int u = ia; u <= ib; ++u) {
      if (!at(u, v) || !at(u - e, v) || !at(u + e, v) || !at(u, v - e) || !at(u, v + e)) {
        continue;
      }
      const double du = (u - m.centre.x) / m.rx;
      const double rho2 = du * du + dv * dv;
      const double dd = static_cast<double>(d[u]);
      a00 += 1.0;  // row_0 = 1
      a01 += du;
      a02 += dv;
      a03 += rho2;
      a11 += du * du;
      a12 += du * dv;
      a13 += du * rho2;
      a22 += dv * dv;
      a23 += dv * rho2;
      a33 += rho2 * rho2;
      b0 += dd;
      b1 += du * dd;
      b2 += dv * dd;
      b3 += rho2 * dd;
      r.sum_dd += dd * dd;
      ++r.n;
    }
  }
  r.ata << a00, a01, a02, a03, a01, a11, a12, a13, a02, a12, a22, a23, a03, a13, a23, a33;
  r.atb << b0, b1, b2, b3;
  return r;
}

// measure_relief with the plain pixel loop (the reference) or the fast one, then the fit.
void measure_relief_impl(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m,
                         bool plain) {
  m.fit_pixels.clear();
  plain = plain || !(m.rx > 0 && m.ry > 0) || box.empty();
  const ReliefSums r = plain ? relief_sums_plain(in, box, m) : relief_sums_fast(in, box, m);
  m.relief_fitted = false;
  if (r.n < 12) return;
  const Eigen::LDLT<Eigen::Matrix4d> ldlt(r.ata);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() ||
      ldlt.vectorD().minCoeff() <= 1e-12 * std::max(1.0, ldlt.vectorD().maxCoeff())) {
    return;  // singular normal equations (a line of pixels, a degenerate ellipse)
  }
  const Eigen::Vector4d coef = ldlt.solve(r.atb);
  const double inv33 = ldlt.solve(Eigen::Vector4d(0, 0, 0, 1))[3];
  m.relief_fitted = true;
  for (int i = 0; i < 4; ++i) m.coef[i] = coef[i];
  // Relief from centre to rim (rho = 1): disparity drops by -k there.
  const double relief_px = -coef[3];
  m.relief_m = relief_px * m.z_surface * m.z_surface / in.cam.fb;
  // Its significance: k over its standard error (residual variance times (A^T A)^-1_33).
  const double ssr = r.sum_dd - coef.dot(r.atb);
  const double sigma2 = std::max(ssr, 0.0) / std::max(1, r.n - 4);
  m.relief_t = relief_px / std::sqrt(std::max(sigma2 * inv33, 1e-12));
}

}  // namespace

void measure_relief(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m) {
  measure_relief_impl(in, box, m, false);
}

void measure_relief_reference(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m) {
  measure_relief_impl(in, box, m, true);
}

void measure_width_and_sides(const MeasureInput& in, HeadMeasurements& m) {
  const cv::Mat& disparity = in.disparity;
  const HeadLocatorOptions& o = in.options;
  const double a_px = in.cam.f * o.head_width_m / m.z_surface;
  const double z_tol = 0.15;
  const float d_near = static_cast<float>(in.cam.fb / std::max(m.z_surface - z_tol, 0.05));
  const float d_far = static_cast<float>(in.cam.fb / (m.z_surface + z_tol));
  std::vector<double> widths;
  long long side_in[2] = {0, 0}, side_all[2] = {0, 0};
  const int band0 = static_cast<int>(m.centre.y - 0.2 * m.ry);
  const int band1 = static_cast<int>(m.centre.y + 0.2 * m.ry);
  const int u0 = std::max(0, static_cast<int>(m.centre.x - 1.1 * a_px));
  const int u1 = std::min(disparity.cols - 1, static_cast<int>(m.centre.x + 1.1 * a_px));
  // A head cut by the border (or by the unreliable left columns): its width is twice that of
  // its visible half, measured from the centre outwards (the cut half is not read).
  const cv::Rect visible =
      visible_region(in, in.cam.fb / std::max(m.z_surface - 0.5 * o.slice_thickness_m, 0.05));
  const bool cut_left = m.centre.x - 0.8 * a_px < visible.x;
  const bool cut_right = m.centre.x + 0.8 * a_px > visible.br().x - 1;
  const bool half_only = in.options.border_centre && cut_left != cut_right;
  for (int v = std::max(band0, 0); v <= std::min(band1, disparity.rows - 1); ++v) {
    const float* d = disparity.ptr<float>(v);
    // The row's width: its in-depth pixels plus the unmeasured ones between them (a hole inside
    // the head is no evidence that it is narrower; holes at its sides do not widen it).
    int in_width = 0, holes = 0, first = -1, holes_at_last = 0, measured = 0;
    for (int u = u0; u <= u1; ++u) {
      const double off = std::abs(u - m.centre.x);
      const bool valid = valid_disparity(d[u]);
      const bool in_depth = valid && d[u] >= d_far && d[u] <= d_near;
      const bool counted = !half_only || (cut_left ? u >= m.centre.x : u <= m.centre.x);
      if (off <= 0.8 * a_px && counted) {
        measured += valid ? 1 : 0;
        if (in_depth) {
          ++in_width;
          if (first < 0) first = u;
          holes_at_last = holes;
        } else if (!valid && first >= 0) {
          ++holes;
        }
      }
      // An unmeasured pixel beside the head is no evidence of a surface there.
      if (off >= 0.6 * a_px && u >= o.unreliable_left_px) {
        const int side = u < m.centre.x ? 0 : 1;
        ++side_all[side];
        side_in[side] += in_depth ? 1 : 0;
      }
    }
    if (measured > 0) {  // an unmeasured row: no width
      widths.push_back((in_width + holes_at_last) * (half_only ? 2 : 1));
    }
  }
  m.width_ratio = widths.empty() ? 0.0 : median(widths) / (0.9 * a_px);
  // The fuller of the two sides (a box corner or a poster edge has one full side).
  m.side_fill = 0;
  for (int side = 0; side < 2; ++side) {
    if (side_all[side] > 0) {
      m.side_fill = std::max(
          m.side_fill, static_cast<double>(side_in[side]) / static_cast<double>(side_all[side]));
    }
  }
}

void measure_above(const MeasureInput& in, const cv::Rect& box, HeadMeasurements& m) {
  const cv::Mat& disparity = in.disparity;
  const double a_px = in.cam.f * in.options.head_width_m / m.z_surface;
  const float d_far = static_cast<float>(in.cam.fb / (m.z_surface + 0.15));
  const int gap = std::max(5, static_cast<int>(0.1 * a_px));
  const int v1 = box.y - gap, v0 = v1 - std::max(3, static_cast<int>(0.4 * a_px));
  const int u0 = std::max(0, static_cast<int>(m.centre.x - 0.4 * a_px));
  const int u1 = std::min(disparity.cols - 1, static_cast<int>(m.centre.x + 0.4 * a_px));
  long long hit = 0, all = 0;
  for (int v = std::max(v0, 0); v < std::max(v1, 0); ++v) {
    const float* d = disparity.ptr<float>(v);
    for (int u = u0; u <= u1; ++u) {
      ++all;
      // Anything measured not farther than the head counts (the body below a false candidate on
      // the chest is nearer: the camera looks down); an unmeasured pixel is no evidence.
      hit += valid_disparity(d[u]) && d[u] >= d_far ? 1 : 0;
    }
  }
  m.above_fill = all > 0 ? static_cast<double>(hit) / static_cast<double>(all) : 0.0;
}

void measure_below(const MeasureInput& in, HeadMeasurements& m) {
  // Where the shoulders would be, 0.30..0.55 m under the head's front surface along the floor's
  // up direction (the camera's -y without a floor), +-0.22 m wide, the strip holds the body (at
  // most body_depth_tolerance_m farther) or something nearer that hides it; a face on a board in
  // the air has the room behind it.
  const cv::Mat& disparity = in.disparity;
  const LocatorCamera& c = in.cam;
  const cv::Vec3d up = up_of(in.floor);
  const cv::Vec3d front((m.centre.x - c.cx) * m.z_surface / c.f,
                        (m.centre.y - c.cy) * m.z_surface / c.f, m.z_surface);
  const cv::Vec3d top = front - 0.30 * up, bottom = front - 0.55 * up;
  m.below_fill = 1;
  if (top[2] <= 0.05 || bottom[2] <= 0.05) return;
  const auto row_of = [&](const cv::Vec3d& p) { return c.cy + c.f * p[1] / p[2]; };
  const auto col_of = [&](const cv::Vec3d& p) { return c.cx + c.f * p[0] / p[2]; };
  const int v0 = static_cast<int>(std::lround(std::min(row_of(top), row_of(bottom))));
  const int v1 = static_cast<int>(std::lround(std::max(row_of(top), row_of(bottom))));
  const double half_px = c.f * 0.22 / std::max(top[2], bottom[2]);
  const double uc = 0.5 * (col_of(top) + col_of(bottom));
  const int u0 = static_cast<int>(std::lround(uc - half_px));
  const int u1 = static_cast<int>(std::lround(uc + half_px));
  const float d_body =
      static_cast<float>(c.fb / (std::max(top[2], bottom[2]) + in.options.body_depth_tolerance_m));
  // The whole strip counts; only its measured in-image part is read.
  const long long all = static_cast<long long>(v1 - v0 + 1) * (u1 - u0 + 1);
  long long hit = 0, valid = 0;
  const int ua = std::max({u0, 0, in.options.unreliable_left_px});
  const int ub = std::min(u1, disparity.cols - 1);
  for (int v = std::max(v0, 0); v <= std::min(v1, disparity.rows - 1); ++v) {
    const float* d = disparity.ptr<float>(v);
    for (int u = ua; u <= ub; ++u) {
      if (!valid_disparity(d[u])) continue;
      ++valid;
      hit += d[u] >= d_body ? 1 : 0;
    }
  }
  // Mostly outside the image or unmeasured: unknown, not evidence against a head.
  if (all > 0 && valid >= all / 3) {
    m.below_fill = static_cast<double>(hit) / static_cast<double>(valid);
  }
}

void measure_level(const MeasureInput& in, const cv::Vec3d& c3, HeadMeasurements& m) {
  // Beside the head at its own height: air. The top of a box, a cabinet or a machine whose
  // corner is head-shaped in depth is a level surface that goes on beside the "head". Over a
  // window 1.1 m wide, from 0.55 m above to 0.15 m below the centre (sampled on a grid of at most
  // about 64 x 41 points), the share of points lying 0.17..0.32 m from the centre horizontally
  // (beyond the head, closer than a neighbour's head) and within -0.10..+0.06 m of its height.
  m.level_share = 0;
  if (!in.floor) return;
  const cv::Mat& disparity = in.disparity;
  const LocatorCamera& c = in.cam;
  const cv::Vec3d up = up_of(in.floor);
  const double px_per_m = c.f / m.z_surface;
  const int u0 = static_cast<int>(m.centre.x - 0.55 * px_per_m);
  const int u1 = static_cast<int>(m.centre.x + 0.55 * px_per_m);
  const int v0 = static_cast<int>(m.centre.y - 0.55 * px_per_m);
  const int v1 = static_cast<int>(m.centre.y + 0.15 * px_per_m);
  const int step = std::max(2, (u1 - u0) / 64);
  LevelRowTest t;
  t.f = c.f, t.cx = c.cx, t.cy = c.cy, t.fb = c.fb;
  t.c3 = c3;
  t.up = up;
  t.u_first = std::max(0, in.options.unreliable_left_px);
  t.cols = disparity.cols;
  long long level = 0, all = 0;
  for (int v = v0; v <= v1; v += step) {
    const float* d = v >= 0 && v < disparity.rows ? disparity.ptr<float>(v) : nullptr;
    if (u1 >= u0) all += (u1 - u0) / step + 1;
    // head_kernels.h: two points a vector, no branch on a point's result.
    level += count_level_points(d, v, u0, u1, step, t);
  }
  m.level_share = all > 0 ? static_cast<double>(level) / static_cast<double>(all) : 0.0;
}

void measure_shape(const MeasureInput& in, HeadMeasurements& m) {
  m.shape_dz.fill(0.0f);
  m.shape_measured.fill(0.0f);
  const cv::Mat& disparity = in.disparity;
  const LocatorCamera& c = in.cam;
  if (!(m.z_surface > 0.05)) return;
  const double px_per_m = c.f / m.z_surface;
  const double cell_w = kShapeWidthM / kShapeCols * px_per_m;
  const double cell_h = (kShapeAboveM + kShapeBelowM) / kShapeRows * px_per_m;
  const double u_left = m.centre.x - 0.5 * kShapeWidthM * px_per_m;
  const double v_top = m.centre.y - kShapeAboveM * px_per_m;
  const int u_min = std::max(0, in.options.unreliable_left_px);
  std::array<float, kShapeSamples * kShapeSamples> dz{};
  // The sample rows and columns (each depends on its cell row or column only).
  int sample_v[kShapeRows][kShapeSamples], sample_u[kShapeCols][kShapeSamples];
  for (int r = 0; r < kShapeRows; ++r) {
    for (int i = 0; i < kShapeSamples; ++i) {
      sample_v[r][i] =
          static_cast<int>(std::floor(v_top + (r + (i + 0.5) / kShapeSamples) * cell_h));
    }
  }
  for (int col = 0; col < kShapeCols; ++col) {
    for (int j = 0; j < kShapeSamples; ++j) {
      sample_u[col][j] =
          static_cast<int>(std::floor(u_left + (col + (j + 0.5) / kShapeSamples) * cell_w));
    }
  }
  for (int r = 0; r < kShapeRows; ++r) {
    for (int col = 0; col < kShapeCols; ++col) {
      int n = 0;
      for (int i = 0; i < kShapeSamples; ++i) {
        const int v = sample_v[r][i];
        if (v < 0 || v >= disparity.rows) continue;
        const float* row = disparity.ptr<float>(v);
        for (int j = 0; j < kShapeSamples; ++j) {
          const int u = sample_u[col][j];
          if (u < u_min || u >= disparity.cols || !valid_disparity(row[u])) continue;
          dz[static_cast<size_t>(n++)] =
              static_cast<float>(c.fb / static_cast<double>(row[u]) - m.z_surface);
        }
      }
      const size_t k = static_cast<size_t>(r) * kShapeCols + static_cast<size_t>(col);
      m.shape_measured[k] = static_cast<float>(n) / (kShapeSamples * kShapeSamples);
      if (n == 0) continue;
      // The median (the (n / 2)-th smallest, 0-based: the upper one of an even n).
      m.shape_dz[k] = std::clamp(small_kth_smallest(dz.data(), n, n / 2), -1.0f, 1.0f);
    }
  }
}

std::optional<HeadMeasurements> measure_head_first(const MeasureInput& in, const cv::Rect& box,
                                                   const HeadSlice& slice) {
  std::optional<HeadMeasurements> m = measure_centre(in, box, slice.d_lo, slice.d_hi);
  if (!m) return m;
  measure_relief(in, head_box_of(in, box, *m), *m);
  measure_width_and_sides(in, *m);
  measure_above(in, head_box_of(in, box, *m), *m);
  measure_below(in, *m);
  return m;
}

cv::Vec3d head_centre_left(const HeadMeasurements& m, const LocatorCamera& cam,
                           const HeadLocatorOptions& options) {
  const double z_centre = m.z_surface + options.center_depth_offset_m * m.centre_offset_share;
  return {(m.centre.x - cam.cx) * z_centre / cam.f, (m.centre.y - cam.cy) * z_centre / cam.f,
          z_centre};
}

void measure_head_rest(const MeasureInput& in, HeadMeasurements& m) {
  measure_level(in, head_centre_left(m, in.cam, in.options), m);
  measure_shape(in, m);
}

std::optional<HeadMeasurements> measure_head(const MeasureInput& in, const cv::Rect& box,
                                             const HeadSlice& slice) {
  // The order of the original single pass: centre, relief, width and sides, above, below, level,
  // shape (each writes its own fields and reads only measure_centre's).
  std::optional<HeadMeasurements> m = measure_head_first(in, box, slice);
  if (m) measure_head_rest(in, *m);
  return m;
}

const char* rejection_name(Rejection r) {
  switch (r) {
    case Rejection::kNone:
      return "";
    case Rejection::kScore:
      return "score";
    case Rejection::kSize:
      return "size";
    case Rejection::kOnSurface:
      return "on surface";
    case Rejection::kNoBody:
      return "no body";
    case Rejection::kCovered:
      return "covered";
    case Rejection::kHeight:
      return "height";
    case Rejection::kLevel:
      return "beside a level surface";
    case Rejection::kFlat:
      return "flat";
    case Rejection::kTooDeep:
      return "too deep";
    case Rejection::kInside:
      return "inside";
    case Rejection::kHaar:
      return "haar";
    case Rejection::kNoDepth:
      return "no depth";
    case Rejection::kBelow:
      return "below a head";
    case Rejection::kVerifier:
      return "verifier";
    case Rejection::kMeasured:
      return "measured";
  }
  return "";
}

void add_rejection_counts(HeadRejections& a, const HeadRejections& b) {
  // A field added to HeadRejections must be added here too.
  static_assert(sizeof(HeadRejections) == 14 * sizeof(int));
  for (int HeadRejections::*f :
       {&HeadRejections::score, &HeadRejections::flat, &HeadRejections::too_deep,
        &HeadRejections::size, &HeadRejections::on_surface, &HeadRejections::covered,
        &HeadRejections::inside, &HeadRejections::below, &HeadRejections::no_body,
        &HeadRejections::level, &HeadRejections::height, &HeadRejections::haar,
        &HeadRejections::no_depth, &HeadRejections::verifier})
    a.*f += b.*f;
}

void count_rejection(HeadRejections& c, Rejection r) {
  switch (r) {
    case Rejection::kNone:
      break;
    case Rejection::kScore:
      ++c.score;
      break;
    case Rejection::kSize:
      ++c.size;
      break;
    case Rejection::kOnSurface:
      ++c.on_surface;
      break;
    case Rejection::kNoBody:
      ++c.no_body;
      break;
    case Rejection::kCovered:
      ++c.covered;
      break;
    case Rejection::kHeight:
      ++c.height;
      break;
    case Rejection::kLevel:
      ++c.level;
      break;
    case Rejection::kFlat:
      ++c.flat;
      break;
    case Rejection::kTooDeep:
      ++c.too_deep;
      break;
    case Rejection::kInside:
      ++c.inside;
      break;
    case Rejection::kHaar:
      ++c.haar;
      break;
    case Rejection::kNoDepth:
      ++c.no_depth;
      break;
    case Rejection::kBelow:
      ++c.below;
      break;
    case Rejection::kVerifier:
      ++c.verifier;
      break;
    case Rejection::kMeasured:
      break;
  }
}

Rejection decide_shape(const HeadDetection& det, bool floor_known, const HeadLocatorOptions& o) {
  if (det.correlation < o.min_correlation || det.skin_share > o.max_skin_share ||
      det.skin_share < o.min_skin_share) {
    return Rejection::kScore;
  }
  if (det.width_ratio < o.min_width_ratio || det.width_ratio > o.max_width_ratio) {
    return Rejection::kSize;
  }
  if (det.side_fill > o.max_side_fill) return Rejection::kOnSurface;
  if (det.below_fill < o.min_below_fill) return Rejection::kNoBody;
  if (det.above_fill > o.max_above_fill) return Rejection::kCovered;
  if (floor_known && (det.height_m < o.min_head_height_m || det.height_m > o.max_head_height_m)) {
    return Rejection::kHeight;
  }
  if (det.level_share > o.max_level_share) return Rejection::kLevel;
  return Rejection::kNone;
}

Rejection decide_relief(const HeadDetection& det, bool relief_fitted, double spread_m,
                        const HeadLocatorOptions& o) {
  if (!relief_fitted || !relief_is_convex(det, o)) return Rejection::kFlat;
  if (det.relief_m > o.max_relief_m || spread_m > o.max_depth_spread_m) return Rejection::kTooDeep;
  return Rejection::kNone;
}

bool inside_an_accepted_head(const cv::Point2d& centre, double z,
                             const std::vector<HeadDetection>& heads) {
  const cv::Point pc(static_cast<int>(centre.x), static_cast<int>(centre.y));
  return std::any_of(heads.begin(), heads.end(), [&](const HeadDetection& h) {
    return h.box.contains(pc) && std::abs(h.center_left[2] - z) < 0.3;
  });
}

}  // namespace headloc
