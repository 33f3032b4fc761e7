#include "headloc/testing/sensor_effects.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <ostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegToRad = kPi / 180.0;
// The lens's undistortion is computed on a grid this coarse and interpolated bilinearly: the
// displacement field of a plausible lens bends by < 0.003 px per px^2, so the interpolation error
// stays below 0.01 px while the iterative undistortion runs on 1/16 of the pixels.
constexpr int kLensGridStep = 4;
// Linear light is quantised to this many levels before the gamma encoding look-up.
constexpr int kEncodeLevels = 4096;

std::string str(double v) { return significant(v); }

void require_range(double v, double lo, double hi, const std::string& field) {
  require_option(std::isfinite(v) && v >= lo && v <= hi, field, str(v), str(lo) + ".." + str(hi));
}

// Seeds of the two cameras' noise: the seed mixed (splitmix64) so that seeds 1 and 2 share nothing.
std::uint64_t mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

cv::Matx33d rotation_from_axis_angle(cv::Vec3d axis, double angle_rad) {
  const double n = cv::norm(axis);
  cv::Vec3d rvec = n > 0 ? axis * (angle_rad / n) : cv::Vec3d(0, 0, 0);
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  return R;
}

cv::Matx33d rotation_from_small_angles_deg(const cv::Vec3d& deg) {
  cv::Matx33d R;
  cv::Rodrigues(cv::Vec3d(deg[0], deg[1], deg[2]) * kDegToRad, R);
  return R;
}

cv::Mat distortion_of(const LensEffect& lens, bool right) {
  const double s = right ? lens.right_scale : 1.0;
  return (cv::Mat_<double>(1, 5) << s * lens.k1, s * lens.k2, s * lens.p1, s * lens.p2,
          s * lens.k3);
}

bool camera_is(Camera c, bool right) {
  return c == Camera::kBoth || (right ? c == Camera::kRight : c == Camera::kLeft);
}

bool bump_active(const SensorEffects& e, bool right) {
  return e.bump.from_frame >= 0 && e.frame_index >= e.bump.from_frame && e.bump.angle_deg != 0 &&
         camera_is(e.bump.camera, right);
}

bool shutter_active(const SensorEffects& e) {
  return e.rolling_shutter.readout_ms > 0 &&
         (e.rolling_shutter.velocity_px_s[0] != 0 || e.rolling_shutter.velocity_px_s[1] != 0);
}

// 1. Motion blur: a normalised line of length_px along angle_deg, drawn anti-aliased.
cv::Mat motion_blur(const cv::Mat& image, const cv::Mat& moving, const MotionBlurEffect& blur) {
  const int half = static_cast<int>(std::ceil(blur.length_px / 2.0)) + 1;
  const int side = 2 * half + 1;
  cv::Mat kernel = cv::Mat::zeros(side, side, CV_32F);
  // Samples along the segment, bilinearly splatted: the kernel's length and direction are exact
  // to a fraction of a pixel for any length (also below one pixel).
  const int samples = std::max(8, static_cast<int>(blur.length_px * 8));
  const double c = std::cos(blur.angle_deg * kDegToRad), s = std::sin(blur.angle_deg * kDegToRad);
  for (int i = 0; i < samples; ++i) {
    const double t = ((i + 0.5) / samples - 0.5) * blur.length_px;
    const double x = half + t * c, y = half + t * s;
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
    kernel.at<float>(y0, x0) += (1 - fx) * (1 - fy);
    kernel.at<float>(y0, x0 + 1) += fx * (1 - fy);
    kernel.at<float>(y0 + 1, x0) += (1 - fx) * fy;
    kernel.at<float>(y0 + 1, x0 + 1) += fx * fy;
  }
  kernel /= cv::sum(kernel)[0];
  cv::Mat blurred;
  cv::filter2D(image, blurred, -1, kernel, {-1, -1}, 0, cv::BORDER_REPLICATE);
  if (moving.empty()) return blurred;
  // A moving object smears over its own edge: its blurred mask says where the blur is seen.
  cv::Mat alpha, alpha_blurred;
  moving.convertTo(alpha, CV_32F, 1.0 / 255.0);
  cv::filter2D(alpha, alpha_blurred, -1, kernel, {-1, -1}, 0, cv::BORDER_REPLICATE);
  alpha = cv::max(alpha, alpha_blurred);
  cv::Mat out(image.size(), CV_8UC3);
  for (int v = 0; v < image.rows; ++v) {
    const float* a = alpha.ptr<float>(v);
    const cv::Vec3b* b = blurred.ptr<cv::Vec3b>(v);
    const cv::Vec3b* i = image.ptr<cv::Vec3b>(v);
    cv::Vec3b* o = out.ptr<cv::Vec3b>(v);
    for (int u = 0; u < image.cols; ++u) {
      for (int k = 0; k < 3; ++k) {
        o[u][k] = cv::saturate_cast<std::uint8_t>(a[u] * b[u][k] + (1 - a[u]) * i[u][k]);
      }
    }
  }
  return out;
}

// For each raw pixel, where the true lens looks in the ideal (undistorted) image: K undistort(K^-1
// p), on a coarse grid (CV_64FC2, one point per kLensGridStep pixels, one past the last column).
cv::Mat lens_grid(const cv::Matx33d& K, const cv::Mat& D, cv::Size size) {
  const int gw = (size.width - 1) / kLensGridStep + 2, gh = (size.height - 1) / kLensGridStep + 2;
  cv::Mat points(gh * gw, 1, CV_32FC2);
  for (int j = 0; j < gh; ++j) {
    for (int i = 0; i < gw; ++i) {
      points.at<cv::Vec2f>(j * gw + i) = {static_cast<float>(i * kLensGridStep),
                                          static_cast<float>(j * kLensGridStep)};
    }
  }
  cv::Mat undistorted;
  cv::undistortPoints(points, undistorted, K, D, cv::noArray(), K,
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 1e-7));
  cv::Mat grid;
  undistorted.reshape(2, gh).convertTo(grid, CV_64FC2);
  return grid;
}

// 2. The raw image's sampling map into the (blurred) ideal image: lens, bump and rolling shutter.
// shutter_scale 0 leaves the rolling shutter out (the static part of a partly moving scene).
void raw_map(const SensorEffects& e, const cv::Matx33d& K, bool right, cv::Size size,
             double shutter_scale, cv::Mat& map_x, cv::Mat& map_y) {
  map_x.create(size, CV_32F);
  map_y.create(size, CV_32F);
  cv::Mat grid;
  if (e.lens.enabled) grid = lens_grid(K, distortion_of(e.lens, right), size);
  const cv::Matx33d H_inv =
      bump_homography(e.bump, K, bump_active(e, right) ? e.frame_index : -1).inv();
  const double readout_s = e.rolling_shutter.readout_ms / 1000.0 * shutter_scale;
  // Rows are independent: split over OpenCV's thread pool (the result does not depend on it).
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      const double tau = (v - size.height / 2.0) / size.height * readout_s;
      const double sx = e.rolling_shutter.velocity_px_s[0] * tau;
      const double sy = e.rolling_shutter.velocity_px_s[1] * tau;
      float* mx = map_x.ptr<float>(v);
      float* my = map_y.ptr<float>(v);
      const int j = v / kLensGridStep;
      const double fy = static_cast<double>(v % kLensGridStep) / kLensGridStep;
      for (int u = 0; u < size.width; ++u) {
        double x = u, y = v;
        if (!grid.empty()) {
          const int i = u / kLensGridStep;
          const double fx = static_cast<double>(u % kLensGridStep) / kLensGridStep;
          const cv::Vec2d& a = grid.at<cv::Vec2d>(j, i);
          const cv::Vec2d& b = grid.at<cv::Vec2d>(j, i + 1);
          const cv::Vec2d& c = grid.at<cv::Vec2d>(j + 1, i);
          const cv::Vec2d& d = grid.at<cv::Vec2d>(j + 1, i + 1);
          x = (1 - fy) * ((1 - fx) * a[0] + fx * b[0]) + fy * ((1 - fx) * c[0] + fx * d[0]);
          y = (1 - fy) * ((1 - fx) * a[1] + fx * b[1]) + fy * ((1 - fx) * c[1] + fx * d[1]);
        }
        const cv::Vec3d q = H_inv * cv::Vec3d(x, y, 1.0);
        mx[u] = static_cast<float>(q[0] / q[2] - sx);
        my[u] = static_cast<float>(q[1] / q[2] - sy);
      }
    }
  });
}

cv::Mat to_raw(const cv::Mat& ideal, const cv::Mat& moving, const SensorEffects& e,
               const cv::Matx33d& K, bool right) {
  const bool shutter = shutter_active(e);
  if (!e.lens.enabled && !bump_active(e, right) && !shutter) return ideal;
  cv::Mat map_x, map_y, raw;
  raw_map(e, K, right, ideal.size(), 1.0, map_x, map_y);
  cv::remap(ideal, raw, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  if (!shutter || moving.empty()) return raw;
  // Only the moving pixels are read late: the static part is sampled without the shear, and the
  // mask, carried along with the moving part, chooses.
  cv::Mat static_x, static_y, still, alpha;
  raw_map(e, K, right, ideal.size(), 0.0, static_x, static_y);
  cv::remap(ideal, still, static_x, static_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::remap(moving, alpha, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::Mat out = still.clone();
  raw.copyTo(out, alpha > 127);
  return out;
}

// The dark ellipse of a lens cover: alpha 0..opacity, blurred edge (CV_32FC1).
cv::Mat cover_alpha(const LensCoverEffect& c, cv::Size size) {
  // Area share = pi a b / (w h) with a / b = aspect.
  const double area = c.share * size.width * size.height;
  const double b = std::sqrt(area / (kPi * c.aspect)), a = b * c.aspect;
  cv::Mat alpha = cv::Mat::zeros(size, CV_32F);
  cv::ellipse(alpha, cv::Point2d(c.center.x * size.width, c.center.y * size.height),
              cv::Size2d(a, b), 0, 0, 360, cv::Scalar(c.opacity), cv::FILLED, cv::LINE_AA);
  if (c.blur_px > 0) cv::GaussianBlur(alpha, alpha, cv::Size(), c.blur_px, c.blur_px);
  return alpha;
}

// Per-row light gain of the frame: rows are exposed one after another over the readout, so a
// flickering light gives bands.
std::vector<double> row_light_gains(const SensorEffects& e, int rows) {
  const double t0 = e.frame_index / e.lighting.fps;
  const double readout_s = e.rolling_shutter.readout_ms / 1000.0;
  std::vector<double> g(static_cast<size_t>(rows));
  for (int v = 0; v < rows; ++v) {
    g[static_cast<size_t>(v)] = lighting_gain(e.lighting, t0 + readout_s * v / rows);
  }
  return g;
}

bool photometry_active(const SensorEffects& e, const CameraResponse& cam, bool right) {
  const LightingEffect& l = e.lighting;
  return cam.exposure != 1 || cam.gain != 1 || cam.white_balance != cv::Vec3d(1, 1, 1) ||
         cam.vignetting != 0 || e.noise.shot != 0 || e.noise.read_sigma != 0 ||
         (l.step_frame >= 0 && l.step != 0) || l.flicker_depth != 0 || l.drift_amplitude != 0 ||
         (e.cover.share > 0 && camera_is(e.cover.camera, right));
}

// 3. Photometry in linear light: lighting, exposure, white balance, vignetting, cover, noise, gain.
cv::Mat photometry(const cv::Mat& raw, const SensorEffects& e, const cv::Matx33d& K, bool right,
                   std::uint64_t seed) {
  const CameraResponse& cam = right ? e.right_camera : e.left_camera;
  if (!photometry_active(e, cam, right)) return raw;
  std::array<float, 256> linear{};
  for (int i = 0; i < 256; ++i) linear[static_cast<size_t>(i)] = std::pow(i / 255.0f, e.gamma);
  std::vector<std::uint8_t> encode(kEncodeLevels + 1);
  for (int i = 0; i <= kEncodeLevels; ++i) {
    encode[static_cast<size_t>(i)] = cv::saturate_cast<std::uint8_t>(
        255.0 * std::pow(static_cast<double>(i) / kEncodeLevels, 1.0 / e.gamma));
  }
  const bool noisy = e.noise.shot > 0 || e.noise.read_sigma > 0;
  cv::Mat noise;
  if (noisy) {
    noise.create(raw.size(), CV_32FC3);
    cv::RNG rng(mix(seed ^ (right ? 0x5bd1e995ULL : 0x1b873593ULL)));
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
  }
  const cv::Mat alpha = e.cover.share > 0 && camera_is(e.cover.camera, right)
                            ? cover_alpha(e.cover, raw.size())
                            : cv::Mat();
  const std::vector<double> light = row_light_gains(e, raw.rows);
  const double cx = K(0, 2), cy = K(1, 2);
  const double r2_corner = std::max(cx, raw.cols - cx) * std::max(cx, raw.cols - cx) +
                           std::max(cy, raw.rows - cy) * std::max(cy, raw.rows - cy);
  const float read_var = static_cast<float>(e.noise.read_sigma * e.noise.read_sigma / 65025.0);
  const float shot = static_cast<float>(e.noise.shot / 255.0);
  const float gain = static_cast<float>(cam.gain);
  const float exposure = static_cast<float>(cam.exposure);
  const float vignetting = static_cast<float>(cam.vignetting);
  const double inv_r2_corner = 1.0 / r2_corner;
  std::array<float, 3> cover_lin{};
  for (int k = 0; k < 3; ++k)
    cover_lin[k] = std::pow(static_cast<float>(e.cover.color[k]) / 255.f, e.gamma);
  std::array<float, 3> wb{};
  for (int k = 0; k < 3; ++k) wb[static_cast<size_t>(k)] = static_cast<float>(cam.white_balance[k]);
  cv::Mat out(raw.size(), CV_8UC3);
  cv::parallel_for_(cv::Range(0, raw.rows), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      const cv::Vec3b* in = raw.ptr<cv::Vec3b>(v);
      cv::Vec3b* o = out.ptr<cv::Vec3b>(v);
      const cv::Vec3f* n = noisy ? noise.ptr<cv::Vec3f>(v) : nullptr;
      const float* a = alpha.empty() ? nullptr : alpha.ptr<float>(v);
      const double dy2 = (v - cy) * (v - cy);
      const float light_v = static_cast<float>(light[static_cast<size_t>(v)]);
      for (int u = 0; u < raw.cols; ++u) {
        const float r2 = static_cast<float>(((u - cx) * (u - cx) + dy2) * inv_r2_corner);
        const float base = light_v * exposure * (1.0f - vignetting * r2);
        for (int k = 0; k < 3; ++k) {
          float s = linear[in[u][k]] * base * wb[static_cast<size_t>(k)];
          if (a != nullptr) s = s * (1 - a[u]) + a[u] * cover_lin[static_cast<size_t>(k)] * light_v;
          if (noisy) s += n[u][k] * std::sqrt(shot * std::max(s, 0.0f) + read_var);
          const float y = std::clamp(gain * s, 0.0f, 1.0f);
          o[u][k] = encode[static_cast<size_t>(y * kEncodeLevels + 0.5f)];
        }
      }
    }
  });
  return out;
}

// 4. Bayer: keep the pattern's channel at each pixel (R at even rows and even columns, B at odd
// rows and odd columns: the layout OpenCV's COLOR_BayerBG2BGR reads) and demosaic.
cv::Mat bayer(const cv::Mat& image, int algorithm) {
  cv::Mat mosaic(image.size(), CV_8UC1);
  for (int v = 0; v < image.rows; ++v) {
    const cv::Vec3b* in = image.ptr<cv::Vec3b>(v);
    std::uint8_t* m = mosaic.ptr<std::uint8_t>(v);
    for (int u = 0; u < image.cols; ++u) {
      const int channel = (v % 2 == 0) ? (u % 2 == 0 ? 2 : 1) : (u % 2 == 0 ? 1 : 0);
      m[u] = in[u][channel];
    }
  }
  static constexpr std::array<int, 3> kCodes = {cv::COLOR_BayerBG2BGR, cv::COLOR_BayerBG2BGR_VNG,
                                                cv::COLOR_BayerBG2BGR_EA};
  cv::Mat out;
  cv::cvtColor(mosaic, out, kCodes[static_cast<size_t>(algorithm)]);
  return out;
}

// 5. JPEG round trip.
cv::Mat jpeg(const cv::Mat& image, int quality) {
  std::vector<std::uint8_t> bytes;
  if (!cv::imencode(".jpg", image, bytes, {cv::IMWRITE_JPEG_QUALITY, quality})) {
    throw Error("apply_sensor_effects: JPEG encoding failed");
  }
  return cv::imdecode(bytes, cv::IMREAD_COLOR);
}

// 6. Rectification with the believed calibration (right camera: rotation error, row offset).
cv::Mat rectify(const cv::Mat& raw, const SensorEffects& e, const cv::Matx33d& K, bool right) {
  if (!e.lens.enabled) return raw;
  cv::Matx33d R_believed = cv::Matx33d::eye();
  cv::Matx33d P = K;
  if (right) {
    R_believed = rotation_from_small_angles_deg(e.lens.rotation_error_deg);
    P(1, 2) += e.lens.vertical_offset_px;
  }
  cv::Mat map_x, map_y, out;
  const cv::Mat D_believed = distortion_of(e.lens, right) * e.lens.calibrated_distortion;
  cv::initUndistortRectifyMap(K, D_believed, R_believed, P, raw.size(), CV_32FC1, map_x, map_y);
  cv::remap(raw, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return out;
}

cv::Mat one_camera(const cv::Mat& ideal, const cv::Mat& moving, const SensorEffects& e,
                   const cv::Matx33d& K, bool right, std::uint64_t seed) {
  cv::Mat img = ideal;
  if (e.motion_blur.length_px > 0) img = motion_blur(img, moving, e.motion_blur);
  img = to_raw(img, moving, e, K, right);
  img = photometry(img, e, K, right, seed);
  if (e.bayer) img = bayer(img, e.bayer_algorithm);
  if (e.jpeg_quality > 0) img = jpeg(img, e.jpeg_quality);
  img = rectify(img, e, K, right);
  return img.data == ideal.data ? ideal.clone() : img;
}

void require_image(const cv::Mat& image, const std::string& what, cv::Size size, int type) {
  if (image.empty() || image.type() != type || image.size() != size) {
    std::ostringstream s;
    s << "apply_sensor_effects: " << what << " is " << image.cols << "x" << image.rows
      << " of type " << image.type() << ", expected " << size.width << "x" << size.height
      << " of type " << type << (type == CV_8UC3 ? " (8-bit BGR)" : " (8-bit mask)");
    throw Error(s.str());
  }
}

void validate_camera(const CameraResponse& c, const std::string& n) {
  require_range(c.exposure, 0.25, 4, n + ".exposure");
  require_range(c.gain, 0.25, 4, n + ".gain");
  for (int k = 0; k < 3; ++k) {
    require_range(c.white_balance[k], 0.5, 2, n + ".white_balance[" + std::to_string(k) + "]");
  }
  require_range(c.vignetting, 0, 0.8, n + ".vignetting");
}

void validate_lens(const LensEffect& l) {
  require_range(l.k1, -1, 1, "lens.k1");
  require_range(l.k2, -1, 1, "lens.k2");
  require_range(l.k3, -1, 1, "lens.k3");
  require_range(l.p1, -0.05, 0.05, "lens.p1");
  require_range(l.p2, -0.05, 0.05, "lens.p2");
  require_range(l.right_scale, 0.5, 1.5, "lens.right_scale");
  require_range(l.calibrated_distortion, 0, 2, "lens.calibrated_distortion");
  for (int k = 0; k < 3; ++k) {
    require_range(l.rotation_error_deg[k], -0.1, 0.1,
                  "lens.rotation_error_deg[" + std::to_string(k) + "]");
  }
  require_range(l.vertical_offset_px, -0.5, 0.5, "lens.vertical_offset_px");
}

void validate_sequence(const SensorEffects& e) {
  const LightingEffect& l = e.lighting;
  require_range(l.fps, 1, 1000, "lighting.fps");
  require_option(l.step_frame >= -1, "lighting.step_frame", std::to_string(l.step_frame),
                 ">= -1 (-1 = off)");
  require_range(l.step, -0.9, 2, "lighting.step");
  require_range(l.flicker_hz, 1, 1000, "lighting.flicker_hz");
  require_range(l.flicker_depth, 0, 1, "lighting.flicker_depth");
  require_range(l.exposure_ms, 0.01, 1000.0 / l.fps, "lighting.exposure_ms");
  require_range(l.drift_amplitude, 0, 0.8, "lighting.drift_amplitude");
  require_range(l.drift_period_s, 0.1, 1e5, "lighting.drift_period_s");
  const LensCoverEffect& c = e.cover;
  require_option(c.camera != Camera::kBoth, "cover.camera", "both", "left or right");
  require_range(c.share, 0, 0.9, "cover.share");
  require_range(c.center.x, 0, 1, "cover.center.x");
  require_range(c.center.y, 0, 1, "cover.center.y");
  require_range(c.aspect, 0.2, 5, "cover.aspect");
  require_range(c.opacity, 0, 1, "cover.opacity");
  require_range(c.blur_px, 0, 200, "cover.blur_px");
  for (int k = 0; k < 3; ++k) {
    require_range(c.color[k], 0, 255, "cover.color[" + std::to_string(k) + "]");
  }
  const BumpEffect& b = e.bump;
  require_option(b.camera != Camera::kBoth, "bump.camera", "both", "left or right");
  require_option(b.from_frame >= -1, "bump.from_frame", std::to_string(b.from_frame),
                 ">= -1 (-1 = off)");
  require_option(std::isfinite(cv::norm(b.axis)) && cv::norm(b.axis) > 1e-9, "bump.axis",
                 str(b.axis[0]) + "," + str(b.axis[1]) + "," + str(b.axis[2]), "non-zero");
  require_range(b.angle_deg, -10, 10, "bump.angle_deg");
  require_option(e.frame_index >= 0, "frame_index", std::to_string(e.frame_index), ">= 0");
}

double uniform(std::mt19937_64& rng, double lo, double hi) {
  // From the raw 64 bits (std::uniform_real_distribution differs between standard libraries).
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

}  // namespace

void SensorEffects::validate() const {
  validate_lens(lens);
  validate_camera(left_camera, "left_camera");
  validate_camera(right_camera, "right_camera");
  require_range(motion_blur.length_px, 0, 40, "motion_blur.length_px");
  require_range(motion_blur.angle_deg, -180, 180, "motion_blur.angle_deg");
  require_range(rolling_shutter.readout_ms, 0, 100, "rolling_shutter.readout_ms");
  require_range(rolling_shutter.velocity_px_s[0], -5000, 5000, "rolling_shutter.velocity_px_s[0]");
  require_range(rolling_shutter.velocity_px_s[1], -5000, 5000, "rolling_shutter.velocity_px_s[1]");
  require_range(noise.shot, 0, 5, "noise.shot");
  require_range(noise.read_sigma, 0, 20, "noise.read_sigma");
  require_option(bayer_algorithm >= 0 && bayer_algorithm <= 2, "bayer_algorithm",
                 std::to_string(bayer_algorithm), "0 (bilinear), 1 (VNG) or 2 (edge-aware)");
  require_option(jpeg_quality >= 0 && jpeg_quality <= 100, "jpeg_quality",
                 std::to_string(jpeg_quality), "0 (off) or 1..100");
  require_range(gamma, 1, 3, "gamma");
  validate_sequence(*this);
}

bool SensorEffects::is_identity() const {
  return !lens.enabled && !photometry_active(*this, left_camera, false) &&
         !photometry_active(*this, right_camera, true) && motion_blur.length_px == 0 &&
         !shutter_active(*this) && !bayer && jpeg_quality == 0 && !bump_active(*this, false) &&
         !bump_active(*this, true);
}

std::ostream& operator<<(std::ostream& os, const SensorEffects& e) {
  os << "SensorEffects{";
  if (e.lens.enabled) {
    os << "lens k1 " << e.lens.k1 << " rot_err_deg " << e.lens.rotation_error_deg << " dy "
       << e.lens.vertical_offset_px << "; ";
  }
  const auto cam = [&](const char* n, const CameraResponse& c) {
    os << n << " exposure " << c.exposure << " gain " << c.gain << " wb " << c.white_balance
       << " vignetting " << c.vignetting << "; ";
  };
  cam("left", e.left_camera);
  cam("right", e.right_camera);
  os << "blur " << e.motion_blur.length_px << " px; readout " << e.rolling_shutter.readout_ms
     << " ms at " << e.rolling_shutter.velocity_px_s << " px/s; noise shot " << e.noise.shot
     << " read " << e.noise.read_sigma << "; bayer " << e.bayer << "; jpeg " << e.jpeg_quality
     << "; frame " << e.frame_index << "}";
  return os;
}

double lighting_gain(const LightingEffect& l, double t_s) {
  double g = 1.0;
  if (l.step_frame >= 0 && t_s * l.fps >= l.step_frame - 1e-9) g *= 1.0 + l.step;
  if (l.flicker_depth > 0) {
    // Mean of 1 + m cos(2 pi f tau) over the exposure [t, t + T].
    const double w = 2 * kPi * l.flicker_hz, T = l.exposure_ms / 1000.0;
    g *= 1.0 + l.flicker_depth * (std::sin(w * (t_s + T)) - std::sin(w * t_s)) / (w * T);
  }
  if (l.drift_amplitude > 0)
    g *= 1.0 + l.drift_amplitude * std::sin(2 * kPi * t_s / l.drift_period_s);
  return g;
}

std::optional<RowToneMap> row_tone_map(const Rig& rig, const SensorEffects& e) {
  e.validate();
  const cv::Size size = rig.image_size;
  const bool per_value = !e.lens.enabled && !bump_active(e, false) && !bump_active(e, true) &&
                         !shutter_active(e) && e.motion_blur.length_px == 0 &&
                         e.left_camera.vignetting == 0 && e.right_camera.vignetting == 0 &&
                         e.noise.shot == 0 && e.noise.read_sigma == 0 && e.cover.share == 0 &&
                         !e.bayer && e.jpeg_quality == 0;
  if (!per_value || size.width < 1 || size.height < 1) return std::nullopt;
  RowToneMap map;
  map.size = size;
  map.left.assign(static_cast<std::size_t>(size.height) * 3 * 256, 0);
  map.right = map.left;
  // Probes whose columns u hold the levels first + u (mod 256), until every level is read; a level
  // seen in two columns must map alike, or the effects are not per value after all.
  std::vector<std::uint8_t> seen(map.left.size() * 2, 0);
  for (int first = 0; first < 256; first += size.width) {
    StereoPair probe;
    probe.left.create(size, CV_8UC3);
    for (int v = 0; v < size.height; ++v) {
      auto* p = probe.left.ptr<cv::Vec3b>(v);
      for (int u = 0; u < size.width; ++u) {
        const auto level = static_cast<std::uint8_t>((first + u) % 256);
        p[u] = {level, level, level};
      }
    }
    probe.right = probe.left.clone();
    const SensorEffectsResult mapped = apply_sensor_effects(probe, rig, e, 0);
    for (int camera = 0; camera < 2; ++camera) {
      const cv::Mat& image = camera == 0 ? mapped.left : mapped.right;
      std::vector<std::uint8_t>& t = camera == 0 ? map.left : map.right;
      for (int v = 0; v < size.height; ++v) {
        const auto* p = image.ptr<cv::Vec3b>(v);
        for (int u = 0; u < size.width; ++u) {
          for (int k = 0; k < 3; ++k) {
            const std::size_t i =
                (static_cast<std::size_t>(v) * 3 + static_cast<std::size_t>(k)) * 256 +
                static_cast<std::size_t>((first + u) % 256);
            std::uint8_t& known = seen[static_cast<std::size_t>(camera) * t.size() + i];
            if (known != 0 && t[i] != p[u][k]) return std::nullopt;
            t[i] = p[u][k];
            known = 1;
          }
        }
      }
    }
  }
  return map;
}

void RowToneMap::apply(cv::Mat& left_image, cv::Mat& right_image) const {
  for (cv::Mat* image : {&left_image, &right_image}) {
    if (image->type() != CV_8UC3 || image->size() != size)
      throw Error("RowToneMap::apply: an image is " + std::to_string(image->cols) + "x" +
                  std::to_string(image->rows) + " of type " + std::to_string(image->type()) +
                  ", expected " + std::to_string(size.width) + "x" + std::to_string(size.height) +
                  " of type " + std::to_string(CV_8UC3));
  }
  for (int camera = 0; camera < 2; ++camera) {
    cv::Mat& image = camera == 0 ? left_image : right_image;
    const std::vector<std::uint8_t>& t = camera == 0 ? left : right;
    for (int v = 0; v < size.height; ++v) {
      auto* p = image.ptr<std::uint8_t>(v);
      const std::uint8_t* row = t.data() + static_cast<std::size_t>(v) * 3 * 256;
      for (int u = 0; u < size.width; ++u, p += 3) {
        p[0] = row[p[0]];
        p[1] = row[256 + p[1]];
        p[2] = row[512 + p[2]];
      }
    }
  }
}

cv::Matx33d bump_homography(const BumpEffect& bump, const cv::Matx33d& K, int frame_index) {
  if (bump.from_frame < 0 || frame_index < bump.from_frame || bump.angle_deg == 0) {
    return cv::Matx33d::eye();
  }
  return K * rotation_from_axis_angle(bump.axis, bump.angle_deg * kDegToRad) * K.inv();
}

SensorEffects realistic_sensor_effects(std::uint64_t seed) {
  std::mt19937_64 rng(mix(seed));
  const auto u = [&](double lo, double hi) { return uniform(rng, lo, hi); };
  SensorEffects e;
  e.lens.enabled = true;
  e.lens.k1 = u(-0.3, -0.1);
  e.lens.k2 = u(0.0, 0.1);
  e.lens.p1 = u(-0.001, 0.001);
  e.lens.p2 = u(-0.001, 0.001);
  e.lens.right_scale = u(0.9, 1.1);
  e.lens.rotation_error_deg = {u(-0.07, 0.07), u(-0.07, 0.07), u(-0.07, 0.07)};
  e.lens.vertical_offset_px = u(-0.4, 0.4);
  for (CameraResponse* c : {&e.left_camera, &e.right_camera}) {
    c->exposure = u(0.87, 1.15);
    c->gain = u(0.92, 1.1);
    c->white_balance = {u(0.92, 1.08), 1.0, u(0.92, 1.08)};
    c->vignetting = u(0.2, 0.4);
  }
  e.motion_blur.length_px = u(0.0, 3.0);
  e.motion_blur.angle_deg = u(-180, 180);
  e.rolling_shutter.readout_ms = u(20, 30);
  e.rolling_shutter.velocity_px_s = {u(-60, 60), u(-20, 20)};
  e.noise.shot = u(0.1, 0.4);
  e.noise.read_sigma = u(1.0, 2.5);
  e.bayer = true;
  e.jpeg_quality = static_cast<int>(std::lround(u(75, 92)));
  return e;
}

SensorEffectsResult apply_sensor_effects(const StereoPair& ideal, const Rig& rig,
                                         const SensorEffects& effects, std::uint64_t seed) {
  Stopwatch watch;
  effects.validate();
  const cv::Size size = rig.image_size;
  require_image(ideal.left, "left", size, CV_8UC3);
  require_image(ideal.right, "right", size, CV_8UC3);
  if (!ideal.moving_left.empty()) require_image(ideal.moving_left, "moving_left", size, CV_8UC1);
  if (!ideal.moving_right.empty()) {
    require_image(ideal.moving_right, "moving_right", size, CV_8UC1);
  }
  const cv::Matx33d K(rig.P1(0, 0), 0, rig.P1(0, 2), 0, rig.P1(1, 1), rig.P1(1, 2), 0, 0, 1);
  SensorEffectsResult r;
  r.left = one_camera(ideal.left, ideal.moving_left, effects, K, false, seed);
  r.right = one_camera(ideal.right, ideal.moving_right, effects, K, true, seed);
  r.light_gain = lighting_gain(effects.lighting, effects.frame_index / effects.lighting.fps +
                                                     effects.rolling_shutter.readout_ms / 2000.0);
  r.ms = watch.elapsed_ms();
  return r;
}

}  // namespace headloc
