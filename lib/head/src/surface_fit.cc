#include "headloc/head/surface_fit.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/select.h"
#include "headloc/head/head_kernels.h"

namespace headloc {
namespace {

// Grey float copy of img(roi), smoothed.
cv::Mat grey_roi(const cv::Mat& img, const cv::Rect& roi, double sigma) {
  cv::Mat grey;
  if (img.channels() == 3) {
    cv::cvtColor(img(roi), grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = img(roi);
  }
  cv::Mat f;
  grey.convertTo(f, CV_32F);
  if (sigma > 0) cv::GaussianBlur(f, f, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  return f;
}

// The surface model of the header: d(p) = a0 + a1 du + a2 dv + k rho^2 = coef . phi(p).
double model_disparity(const double coef[4], const cv::Vec4d& phi) {
  double d = 0;
  for (int a = 0; a < 4; ++a) d += coef[a] * phi[a];
  return d;
}

// The head's pixels, subsampled evenly to at most max_pixels, with their basis functions
// phi = (1, du, dv, rho^2) and their bounding box.
struct FitPixels {
  std::vector<cv::Point> px;
  std::vector<cv::Vec4d> phi;
  int u_min, u_max, v_min, v_max;
};

FitPixels sample_pixels(const std::vector<cv::Point>& pixels, cv::Point2d centre, double rx,
                        double ry, int max_pixels, cv::Size image) {
  const size_t step = std::max<size_t>(
      1, (pixels.size() + static_cast<size_t>(max_pixels) - 1) / static_cast<size_t>(max_pixels));
  FitPixels s{{}, {}, image.width, -1, image.height, -1};
  for (size_t i = 0; i < pixels.size(); i += step) {
    const cv::Point p = pixels[i];
    const double du = (p.x - centre.x) / rx, dv = (p.y - centre.y) / ry;
    s.px.push_back(p);
    s.phi.emplace_back(1.0, du, dv, du * du + dv * dv);
    s.u_min = std::min(s.u_min, p.x), s.u_max = std::max(s.u_max, p.x);
    s.v_min = std::min(s.v_min, p.y), s.v_max = std::max(s.v_max, p.y);
  }
  return s;
}

// The images around the pixels, grey and smoothed: L in the left box, and R and its x-derivative
// (central difference) in the right box that the initial disparities can reach, with a margin.
struct FitImages {
  cv::Rect left_box, right_box;
  cv::Mat left_grey, right_grey, right_dx;
};

std::optional<FitImages> crop_images(const cv::Mat& left, const cv::Mat& right, const FitPixels& s,
                                     const double initial[4], double smooth_sigma_px) {
  double d_lo = 1e9, d_hi = -1e9;
  for (const cv::Vec4d& f : s.phi) {
    const double d = model_disparity(initial, f);
    d_lo = std::min(d_lo, d), d_hi = std::max(d_hi, d);
  }
  const int margin = 4 + static_cast<int>(std::ceil(3 * smooth_sigma_px));
  const cv::Rect frame(0, 0, left.cols, left.rows);
  FitImages im;
  im.left_box = cv::Rect(s.u_min - margin, s.v_min - margin, s.u_max - s.u_min + 1 + 2 * margin,
                         s.v_max - s.v_min + 1 + 2 * margin) &
                frame;
  const int rx0 = static_cast<int>(std::floor(s.u_min - d_hi)) - margin - 2;
  const int rx1 = static_cast<int>(std::ceil(s.u_max - d_lo)) + margin + 2;
  im.right_box =
      cv::Rect(rx0, s.v_min - margin, rx1 - rx0 + 1, s.v_max - s.v_min + 1 + 2 * margin) & frame;
  if (im.left_box.empty() || im.right_box.width < 4) return std::nullopt;
  im.left_grey = grey_roi(left, im.left_box, smooth_sigma_px);
  im.right_grey = grey_roi(right, im.right_box, smooth_sigma_px);
  cv::Sobel(im.right_grey, im.right_dx, CV_32F, 1, 0, 1, 0.5, 0, cv::BORDER_REPLICATE);
  return im;
}

// theta: a0, a1, a2, k, gain, bias.
using Theta = double[6];

// The residuals r = L(p) - (gain R(u - d(p), v) + bias) at theta, with R and R_x sampled
// bilinearly there; pixels whose match leaves the right box are skipped (index says which
// pixel each entry is). The vectors keep their capacity from one iteration to the next.
struct Residuals {
  std::vector<double> r, right_value, right_dx;
  std::vector<int> index;
  void compute(const FitPixels& s, const FitImages& im, const std::vector<double>& left_value,
               const Theta theta) {
    const int n = static_cast<int>(s.px.size());
    r.resize(static_cast<size_t>(n));
    right_value.resize(static_cast<size_t>(n));
    right_dx.resize(static_cast<size_t>(n));
    index.resize(static_cast<size_t>(n));
    SurfaceResidualInput in;  // head_kernels.h
    in.px = s.px.data();
    in.phi = s.phi.data();
    in.left_value = left_value.data();
    in.n = n;
    in.right_grey = &im.right_grey;
    in.right_dx = &im.right_dx;
    in.origin = im.right_box.tl();
    in.theta = theta;
    const size_t used = static_cast<size_t>(
        surface_residuals(in, {r.data(), right_value.data(), right_dx.data(), index.data()}));
    r.resize(used);
    right_value.resize(used);
    right_dx.resize(used);
    index.resize(used);
  }
};

// Robust scale of the residuals: 1.4826 median |r|, at least half a grey level. abs_r: scratch.
double robust_sigma(const std::vector<double>& r, std::vector<double>& abs_r) {
  abs_r.resize(r.size());
  for (size_t i = 0; i < r.size(); ++i) abs_r[i] = std::abs(r[i]);
  return std::max(1.4826 * kth_smallest(abs_r, abs_r.size() / 2), 0.5);
}

// The Gauss-Newton normal equations J^T W J delta = J^T W r with Huber weights
// w = min(1, c / |r|), and the weight sums the residual variance needs.
struct NormalEquations {
  cv::Matx66d h = cv::Matx66d::zeros();
  cv::Vec6d g{0, 0, 0, 0, 0, 0};
  double wsum = 0, wss = 0;  // sum w, sum w r^2
};

NormalEquations huber_normal_equations(const FitPixels& s, const Residuals& res, const Theta theta,
                                       double c) {
  HuberNormalSums sums;  // head_kernels.h; the loop this was is its reference
  huber_normal_sums(s.phi.data(), res.index.data(), res.r.data(), res.right_value.data(),
                    res.right_dx.data(), res.r.size(), theta[4], c, sums);
  NormalEquations ne;
  for (int a = 0; a < 6; ++a) {
    ne.g[a] = sums.g[a];
    for (int b = a; b < 6; ++b) ne.h(a, b) = ne.h(b, a) = sums.h[a][b];
  }
  ne.wsum = sums.wsum;
  ne.wss = sums.wss;
  return ne;
}

// The result from the last system: the coefficients, and the standard error of k from
// sigma^2 [(J^T W J)^-1]_kk (the header's formula); ok = false when the system is singular.
void finish_fit(const NormalEquations& ne, const Theta theta, int used, SurfaceFit& fit) {
  cv::Matx66d cov;
  if (cv::invert(ne.h, cov, cv::DECOMP_CHOLESKY) == 0) return;
  const double sigma2 = ne.wss / std::max(1.0, ne.wsum - 6.0);
  fit.ok = cov(3, 3) > 0 && std::isfinite(theta[3]);
  for (int a = 0; a < 4; ++a) fit.coef[a] = theta[a];
  fit.gain = theta[4];
  fit.bias = theta[5];
  fit.k_se = std::sqrt(std::max(sigma2 * cov(3, 3), 1e-12));
  fit.rms = std::sqrt(sigma2);
  fit.pixels = used;
}

bool valid_input(const cv::Mat& left, const cv::Mat& right, const std::vector<cv::Point>& pixels,
                 double rx, double ry) {
  if (pixels.size() < 16 || left.size() != right.size() || left.type() != right.type() || rx <= 0 ||
      ry <= 0) {
    return false;
  }
  return std::all_of(pixels.begin(), pixels.end(), [&](const cv::Point& p) {
    return p.x >= 0 && p.y >= 0 && p.x < left.cols && p.y < left.rows;
  });
}

}  // namespace

void SurfaceFitOptions::validate() const {
  require_option(max_iterations >= 1 && max_iterations <= 100, "max_iterations",
                 std::to_string(max_iterations), "1..100");
  require_option(smooth_sigma_px >= 0 && smooth_sigma_px <= 5, "smooth_sigma_px",
                 std::to_string(smooth_sigma_px), "0..5");
  require_option(huber_k > 0, "huber_k", std::to_string(huber_k), "> 0");
  require_option(max_pixels >= 16, "max_pixels", std::to_string(max_pixels), ">= 16");
}

SurfaceFit fit_disparity_surface(const cv::Mat& left, const cv::Mat& right,
                                 const std::vector<cv::Point>& pixels, cv::Point2d centre,
                                 double rx, double ry, const double initial[4],
                                 const SurfaceFitOptions& o) {
  SurfaceFit fit;
  if (!valid_input(left, right, pixels, rx, ry)) return fit;
  const FitPixels s = sample_pixels(pixels, centre, rx, ry, o.max_pixels, left.size());
  const std::optional<FitImages> im = crop_images(left, right, s, initial, o.smooth_sigma_px);
  if (!im) return fit;
  const int n = static_cast<int>(s.px.size());
  std::vector<double> left_value(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    const cv::Point& p = s.px[static_cast<size_t>(i)];
    left_value[static_cast<size_t>(i)] =
        static_cast<double>(im->left_grey.at<float>(p.y - im->left_box.y, p.x - im->left_box.x));
  }

  Theta theta = {initial[0], initial[1], initial[2], initial[3], 1.0, 0.0};
  Residuals res;
  res.r.reserve(static_cast<size_t>(n));
  res.right_value.reserve(static_cast<size_t>(n));
  res.right_dx.reserve(static_cast<size_t>(n));
  res.index.reserve(static_cast<size_t>(n));
  std::vector<double> abs_r;
  NormalEquations ne;
  int used = 0;
  bool converged = false;
  for (int it = 0; it < o.max_iterations; ++it) {
    // Gauss-Newton with Huber weights at the current parameters.
    res.compute(s, *im, left_value, theta);
    used = static_cast<int>(res.r.size());
    if (used < std::max(16, n / 2)) return fit;
    ne = huber_normal_equations(s, res, theta, o.huber_k * robust_sigma(res.r, abs_r));
    cv::Vec6d delta;
    if (!cv::solve(ne.h, ne.g, delta, cv::DECOMP_CHOLESKY)) return fit;
    for (int a = 0; a < 6; ++a) theta[a] += delta[a];
    fit.iterations = it + 1;
    // A step of more than 2 px in the mean disparity or the curvature means the start was
    // outside the basin.
    if (!(std::abs(delta[0]) <= 2.0) || !std::isfinite(delta[3])) return fit;
    if (std::abs(delta[0]) < 1e-3 && std::abs(delta[3]) < 1e-3) {
      converged = true;
      break;
    }
  }
  // Not settled within max_iterations (Huber reweighting can keep the estimate moving by less
  // than its noise): the last estimate is still used; `converged` says which.
  fit.converged = converged;
  finish_fit(ne, theta, used, fit);
  return fit;
}

}  // namespace headloc
