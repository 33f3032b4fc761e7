#include "headloc/head/surface_fit.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/select.h"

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
  if (pixels.size() < 16 || left.size() != right.size() || left.type() != right.type() || rx <= 0 ||
      ry <= 0) {
    return fit;
  }
  for (const cv::Point& p : pixels) {
    if (p.x < 0 || p.y < 0 || p.x >= left.cols || p.y >= left.rows) return fit;
  }
  // Pixels (subsampled evenly) and their basis functions.
  const size_t step = std::max<size_t>(1, (pixels.size() + static_cast<size_t>(o.max_pixels) - 1) /
                                              static_cast<size_t>(o.max_pixels));
  std::vector<cv::Point> px;
  std::vector<cv::Vec4d> phi;
  int u_min = left.cols, u_max = -1, v_min = left.rows, v_max = -1;
  for (size_t i = 0; i < pixels.size(); i += step) {
    const cv::Point p = pixels[i];
    const double du = (p.x - centre.x) / rx, dv = (p.y - centre.y) / ry;
    px.push_back(p);
    phi.emplace_back(1.0, du, dv, du * du + dv * dv);
    u_min = std::min(u_min, p.x), u_max = std::max(u_max, p.x);
    v_min = std::min(v_min, p.y), v_max = std::max(v_max, p.y);
  }
  // The images around the pixels: the left box, and the right box the disparities can reach.
  double d_lo = 1e9, d_hi = -1e9;
  for (const cv::Vec4d& f : phi) {
    const double d = initial[0] * f[0] + initial[1] * f[1] + initial[2] * f[2] + initial[3] * f[3];
    d_lo = std::min(d_lo, d), d_hi = std::max(d_hi, d);
  }
  const int margin = 4 + static_cast<int>(std::ceil(3 * o.smooth_sigma_px));
  const cv::Rect frame(0, 0, left.cols, left.rows);
  const cv::Rect lroi = cv::Rect(u_min - margin, v_min - margin, u_max - u_min + 1 + 2 * margin,
                                 v_max - v_min + 1 + 2 * margin) &
                        frame;
  const int rx0 = static_cast<int>(std::floor(u_min - d_hi)) - margin - 2;
  const int rx1 = static_cast<int>(std::ceil(u_max - d_lo)) + margin + 2;
  const cv::Rect rroi =
      cv::Rect(rx0, v_min - margin, rx1 - rx0 + 1, v_max - v_min + 1 + 2 * margin) & frame;
  if (lroi.empty() || rroi.width < 4) return fit;
  const cv::Mat L = grey_roi(left, lroi, o.smooth_sigma_px);
  const cv::Mat R = grey_roi(right, rroi, o.smooth_sigma_px);
  cv::Mat Rx;
  cv::Sobel(R, Rx, CV_32F, 1, 0, 1, 0.5, 0, cv::BORDER_REPLICATE);  // central difference

  // theta: a0, a1, a2, k, gain, bias.
  double theta[6] = {initial[0], initial[1], initial[2], initial[3], 1.0, 0.0};
  const int n = static_cast<int>(px.size());
  std::vector<double> lval(static_cast<size_t>(n)), resid(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    lval[static_cast<size_t>(i)] =
        L.at<float>(px[static_cast<size_t>(i)].y - lroi.y, px[static_cast<size_t>(i)].x - lroi.x);
  }
  cv::Matx66d h;
  std::vector<double> rs, jac_rx, jac_r, absr;
  std::vector<int> idx;
  rs.reserve(static_cast<size_t>(n));
  jac_rx.reserve(static_cast<size_t>(n));
  jac_r.reserve(static_cast<size_t>(n));
  idx.reserve(static_cast<size_t>(n));
  double sigma_robust = 0;
  double wsum = 0, wss = 0;
  int used = 0;
  bool converged = false;
  for (int it = 0; it < o.max_iterations; ++it) {
    h = cv::Matx66d::zeros();
    cv::Vec6d g(0, 0, 0, 0, 0, 0);
    used = 0;
    // Residuals at the current parameters (pixels whose match leaves the right box are skipped).
    rs.clear();
    jac_rx.clear();
    jac_r.clear();
    idx.clear();
    for (int i = 0; i < n; ++i) {
      const cv::Vec4d& f = phi[static_cast<size_t>(i)];
      double d = 0;
      for (int a = 0; a < 4; ++a) d += theta[a] * f[a];
      const double xr = px[static_cast<size_t>(i)].x - d - rroi.x;
      const int yr = px[static_cast<size_t>(i)].y - rroi.y;
      const int x0 = static_cast<int>(std::floor(xr));
      if (x0 < 0 || x0 + 1 >= R.cols || yr < 0 || yr >= R.rows) continue;
      const double a = xr - x0;
      const float* rrow = R.ptr<float>(yr);
      const float* grow = Rx.ptr<float>(yr);
      const double rv = (1 - a) * double{rrow[x0]} + a * double{rrow[x0 + 1]};
      const double gv = (1 - a) * double{grow[x0]} + a * double{grow[x0 + 1]};
      rs.push_back(lval[static_cast<size_t>(i)] - (theta[4] * rv + theta[5]));
      jac_r.push_back(rv);
      jac_rx.push_back(gv);
      idx.push_back(i);
    }
    used = static_cast<int>(rs.size());
    if (used < std::max(16, n / 2)) return fit;
    // Robust scale: 1.4826 median |r|.
    absr.resize(rs.size());
    for (size_t i = 0; i < rs.size(); ++i) absr[i] = std::abs(rs[i]);
    sigma_robust = std::max(1.4826 * kth_smallest(absr, absr.size() / 2), 0.5);
    const double c = o.huber_k * sigma_robust;
    wsum = wss = 0;
    for (size_t j = 0; j < rs.size(); ++j) {
      const cv::Vec4d& f = phi[static_cast<size_t>(idx[j])];
      const double w = std::abs(rs[j]) <= c ? 1.0 : c / std::abs(rs[j]);
      // d(prediction)/d(theta): prediction = gain R(u - d) + bias.
      const double gd = -theta[4] * jac_rx[j];
      const double jrow[6] = {gd * f[0], gd * f[1], gd * f[2], gd * f[3], jac_r[j], 1.0};
      for (int a = 0; a < 6; ++a) {
        const double wa = w * jrow[a];
        g[a] += wa * rs[j];
        for (int b = a; b < 6; ++b) h(a, b) += wa * jrow[b];
      }
      wsum += w;
      wss += w * rs[j] * rs[j];
    }
    for (int a = 0; a < 6; ++a) {
      for (int b = 0; b < a; ++b) h(a, b) = h(b, a);
    }
    cv::Vec6d delta;
    if (!cv::solve(h, g, delta, cv::DECOMP_CHOLESKY)) return fit;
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
  cv::Matx66d cov;
  if (cv::invert(h, cov, cv::DECOMP_CHOLESKY) == 0) return fit;
  const double sigma2 = wss / std::max(1.0, wsum - 6.0);
  fit.ok = cov(3, 3) > 0 && std::isfinite(theta[3]);
  for (int a = 0; a < 4; ++a) fit.coef[a] = theta[a];
  fit.gain = theta[4];
  fit.bias = theta[5];
  fit.k_se = std::sqrt(std::max(sigma2 * cov(3, 3), 1e-12));
  fit.rms = std::sqrt(sigma2);
  fit.pixels = used;
  return fit;
}

}  // namespace headloc
