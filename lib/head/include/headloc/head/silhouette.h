// The head-and-neck silhouette of stereo-color-face-localization.txt Fig. 7 and its correlation
// with a binary depth slice (head_locator.h, steps 3-4).
//
// The model M is binary: an ellipse a wide and 0.8b tall whose top is 0.1b below the window's top,
// and a neck 0.5a wide from the ellipse's lower part to the window's bottom, in a window of
// window_scale a x window_scale b. It is stored as horizontal bands of constant row runs (at most
// max_model_bands), i.e. as a union of rectangles, so that S_IM is one box sum per band.
#pragma once

#include <algorithm>
#include <array>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

struct HeadLocatorOptions;

// Geometry of the silhouette as fractions of the window (x of its width, y of its height).
struct SilhouetteGeometry {
  double ellipse_cx = 0, ellipse_cy = 0, ellipse_rx = 0, ellipse_ry = 0;
  double neck_half_width = 0, neck_top = 0;
};
SilhouetteGeometry silhouette_geometry(const HeadLocatorOptions& options);

// A half-open rectangle [x0, x1) x [y0, y1), window pixels.
struct ModelRect {
  int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

// The silhouette of a w x h window as bands of constant row runs.
std::vector<ModelRect> silhouette_rects(int w, int h, const HeadLocatorOptions& options);

// Box sum over [x0, x1) x [y0, y1) of an integral image (CV_32S, (H+1) x (W+1)), clamped to the
// image; *area is the in-image area.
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

// Pearson correlation of binary I and M over n pixels from S_I, S_M and S_IM (0 where either
// variance is 0).
double pearson_binary(double s_i, double s_m, double s_im, double n);

// C of the window at (x, y) (top-left, may leave the image: only its in-image part counts) from
// the integral image of the binary slice (values 0 / unit), given S_I and the in-image area n.
double model_correlation(const cv::Mat& integral, double unit, const std::vector<ModelRect>& model,
                         int x, int y, double s_i, int n);
// The same for a window wholly inside the image (x, y >= 0, x + width <= integral.cols - 1,
// y + height <= integral.rows - 1; the window's model rects inside it): nothing to clamp, S_M is
// the rects' total area and n the window's, and the box sums are added as integers, which in
// double (model_correlation's sums, exact integers far below 2^53) give the same value. The
// search's fast path: InsideModel holds, for one slice's model and one integral image's row
// stride, each rect's four corners as offsets from the window's top-left entry, and the terms of
// pearson_binary that do not change from window to window (computed as it computes them).
// Compared with model_correlation in tests/head/head_fast_paths_test.cc.
struct InsideModel {
  std::vector<std::array<int, 4>> corners;  // (y1, x1), (y1, x0), (y0, x1), (y0, x0) offsets
  double s_m = 0, n = 0, var_m = 0;
  static InsideModel of(const std::vector<ModelRect>& model, int width, int height,
                        const cv::Mat& integral);
};
double model_correlation_inside(const cv::Mat& integral, double unit, const InsideModel& model,
                                int x, int y, double s_i);

// The binary silhouette for a window of width x height pixels (CV_8UC1, 1 inside), as the search
// uses it (bands of constant runs). For tests and figures.
cv::Mat head_silhouette(int width, int height, const HeadLocatorOptions& options);

// C as the search computes it (integral image, model bands) for the width x height window whose
// top-left is (x, y) in the binary image slice (CV_8UC1, non-zero = 1); the window may leave the
// image, then only its in-image part counts. For tests against reference_correlation.
double integral_correlation(const cv::Mat& slice, int x, int y, int width, int height,
                            const HeadLocatorOptions& options);

// Reference correlation C of binary images I and M of the same size, computed naively. For tests.
double reference_correlation(const cv::Mat& slice_window, const cv::Mat& model);

}  // namespace headloc
