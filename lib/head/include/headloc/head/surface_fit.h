// Photometric fit of a head's disparity surface (beyond the seeds; docs/head.md).
//
// Block matching measures a head's relief (centre nearer than the rim) to about 0.1-0.2 px of
// disparity per pixel, and a head 4 m away has only about 0.25 px of relief. This fit estimates the
// surface directly from the two rectified images instead: over the head's pixels p = (u, v), with
// du = (u - cu) / rx, dv = (v - cv) / ry and rho^2 = du^2 + dv^2, the disparity is modelled as
//
//     d(p) = a0 + a1 du + a2 dv + k rho^2        (a plane, plus a paraboloid of curvature k)
//
// and theta = (a0, a1, a2, k, gain, bias) minimises sum_p w_p (L(p) - gain R(u - d(p), v) - bias)^2
// by Gauss-Newton with Huber weights w_p (the Lucas-Kanade image alignment of a 4-parameter
// disparity surface, with a brightness gain and offset between the cameras). L and R are the
// grey images, lightly smoothed; R is sampled bilinearly. Every pixel contributes, so the
// curvature is measured far more precisely than by fitting a plane to block-matching disparities.
// A flat board gives k = 0 up to noise; a head gives k < 0 (disparity falls towards the rim).
//
// The standard error of k is sqrt(sigma^2 [(J^T W J)^-1]_kk), sigma^2 the weighted residual
// variance; because smoothing correlates neighbouring residuals it is an underestimate, so
// thresholds on k / se are set by evaluation (docs/head.md), not read as a z-test.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

struct SurfaceFitOptions {
  int max_iterations = 12;     // Gauss-Newton steps; 1..100
  double smooth_sigma_px = 0;  // Gaussian smoothing of both images before the fit, px; 0..5
                               // (smoothing blurs the small texture of far faces away)
  double huber_k = 1.345;      // Huber threshold in robust standard deviations; > 0
  int max_pixels = 600;        // larger pixel sets are subsampled evenly to this many; >= 16
  void validate() const;
};

struct SurfaceFit {
  bool ok = false;                // a well-conditioned system, the start within the basin
  bool converged = false;         // the last step moved a0 and k by less than 0.001 px
  double coef[4] = {0, 0, 0, 0};  // a0, a1, a2, k (pixels of disparity)
  double gain = 1, bias = 0;
  double k_se = 0;  // standard error of k, pixels
  double rms = 0;   // weighted residual RMS, grey levels
  int pixels = 0;   // pixels used
  int iterations = 0;
};

// left, right: the rectified pair (8-bit BGR or grey, same size). pixels: the head's pixels in the
// left image (inside the image). centre, rx, ry: the normalisation of du, dv. initial: a0..k from
// block matching (the start of the search; within about a pixel of the truth). Never throws for
// bad data: ok = false when the fit fails (too few pixels, leaves the image, singular system).
SurfaceFit fit_disparity_surface(const cv::Mat& left, const cv::Mat& right,
                                 const std::vector<cv::Point>& pixels, cv::Point2d centre,
                                 double rx, double ry, const double initial[4],
                                 const SurfaceFitOptions& options = {});

}  // namespace headloc
