// What a real camera pair makes of an ideal rendered stereo pair: a post-processing step for the
// synthetic scenes (synthetic_scene.h renders an ideal, noise-light, perfectly rectified pair).
//
// apply_sensor_effects() takes the ideal rectified pair and returns the pair that the rectification
// of a real rig would deliver: distorted by a lens, seen through a sensor and a JPEG encoder, and
// rectified again with a calibration that is slightly wrong. The chain, per camera, in the order a
// camera applies it (every step is off by default, so SensorEffects{} changes nothing):
//
//   ideal rectified image I (8-bit BGR; its pinhole K = [f 0 cx; 0 f cy] from the rig's P1)
//   1. motion blur      I <- I * line kernel (length L px, angle a): the scene moves during the
//                       exposure (optionally only inside a mask: a moving person)
//   2. geometry         raw pixel p = (u, v) samples I at  H^-1 K undistort(K^-1 p) - vel tau(v)
//        undistort      the true lens (Brown-Conrady k1 k2 p1 p2 k3, cv::undistortPoints)
//        H = K R K^-1   a camera bumped by the rotation R about its centre (from a frame onwards)
//        vel tau(v)     rolling shutter: row v is read tau(v) = (v - h/2) / h * readout after the
//                       middle row, so it sees the scene moved by the image velocity times that
//                       (a row-dependent shear; only inside the moving mask when one is given)
//                       Samples outside I repeat its border pixels.
//   3. photometry, in linear light (the 8-bit input is taken as gamma-encoded, x^gamma):
//        s = x^gamma * lighting(t) * exposure * white_balance[c] * vignette(r) * cover(p)
//        y = gain * (s + n),  n ~ N(0, (shot * 255 s + read_sigma^2) / 255^2)
//                           (Poisson-Gaussian shot + read noise in its normal approximation; in
//                           8-bit linear levels Var(255 y) = gain shot 255 y + gain^2 read_sigma^2)
//        clip to [0, 1], encode y^(1/gamma) to 8 bits. lighting(t) is per row: row v's
//        exposure starts readout * v / h after the frame's, so a flickering light gives bands.
//   4. Bayer            keep one channel per pixel (R G / G B) and demosaic (cv::cvtColor,
//                       COLOR_BayerBG2BGR[_VNG|_EA])
//   5. JPEG             cv::imencode(".jpg", quality) + cv::imdecode
//   6. rectification    cv::initUndistortRectifyMap with the BELIEVED calibration: the true
//                       lens (times calibrated_distortion), a rotation error (x, y, z axes) and
//                       a vertical offset of the principal point (right camera), so epipolar
//                       lines are off by up to ~f * 0.1 deg + 0.5 px
//
// Lighting (step, 100 Hz flicker integrated over the exposure, slow drift) is a function of the
// frame's time t = frame_index / fps, so a sequence is rendered by calling apply_sensor_effects
// once per frame with frame_index = k (and a per-frame seed). Everything random (the noise) comes
// from the seed: the same input, options and seed give the same bytes.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

// The pair, 8-bit BGR of the same size. moving_left / moving_right (optional, CV_8UC1, 255 where
// the scene moves, e.g. a walking person) restrict motion blur and rolling shutter to those pixels;
// empty = the whole image moves (a shaking or panning camera).
struct StereoPair {
  cv::Mat left, right;
  cv::Mat moving_left, moving_right;
};

enum class Camera { kLeft, kRight, kBoth };

// Lens distortion, rectified with a slightly wrong rig.
struct LensEffect {
  bool enabled = false;
  // True distortion of both cameras (OpenCV k1 k2 p1 p2 k3, normalised coordinates). Plausible
  // webcam lenses: k1 -0.4..0.1, k2 -0.2..0.3, p1 p2 -0.005..0.005, k3 -0.2..0.2. Accepted:
  // |k1|, |k2|, |k3| <= 1, |p1|, |p2| <= 0.05. The right lens gets right_scale times the left one's
  // coefficients (two lenses of one model differ): 0.5..1.5.
  double k1 = -0.25, k2 = 0.08, p1 = 0.0005, p2 = -0.0005, k3 = 0.0;
  double right_scale = 1.05;
  // The calibration's distortion coefficients as a share of the true ones: 1 = the lens was
  // calibrated right, 0 = rectified as if there were no distortion (the raw image's distortion
  // is then seen whole); 0..2.
  double calibrated_distortion = 1.0;
  // Calibration error of the right camera, degrees, about its x (pitch: shifts rows), y (yaw:
  // shifts columns, a disparity bias) and z (roll: rotates rows) axes; each -0.1..0.1.
  cv::Vec3d rotation_error_deg{0, 0, 0};
  // Right rectified rows off by this much (the believed principal point is off), pixels;
  // -0.5..0.5 (positive: a scene point appears this much lower in the right image).
  double vertical_offset_px = 0.0;
};

// How one camera turns light into grey levels.
struct CameraResponse {
  double exposure = 1.0;  // relative exposure (photons collected); 0.25..4
  double gain = 1.0;      // analogue gain after the photons: scales signal and noise; 0.25..4
  cv::Vec3d white_balance{1, 1, 1};  // B, G, R multipliers in linear light; each 0.5..2
  // Relative brightness at the image corner is 1 - vignetting, falling as (r / r_corner)^2 from
  // the principal point; 0..0.8 (webcams: 0.2-0.5).
  double vignetting = 0.0;
};

// The scene or the camera moves during the exposure: a box filter of length_px along angle_deg
// (0 = image x, 90 = image y). Same in both cameras (they see the same motion).
struct MotionBlurEffect {
  double length_px = 0.0;  // 0 (off)..40
  double angle_deg = 0.0;  // -180..180
};

// Rows read one after another over readout_ms (top first). Row v sees the scene moved by
// velocity_px_s * (v - rows/2) / rows * readout_ms / 1000 relative to the middle row.
struct RollingShutterEffect {
  double readout_ms = 0.0;            // 0 (off)..100 (webcams: 15-33 ms)
  cv::Vec2d velocity_px_s{0.0, 0.0};  // image motion (x, y), pixels per second; each |.| <= 5000
};

// Noise of the sensor in 8-bit levels of LINEAR light at gain 1: Var = shot * mean + read^2.
struct NoiseEffect {
  double shot = 0.0;        // grey levels (variance per level of mean); 0..5 (webcams 0.05-0.5)
  double read_sigma = 0.0;  // grey levels; 0..20 (webcams 0.5-3)
};

// Scene lighting over a sequence (both cameras see the same light), as a gain at time t.
struct LightingEffect {
  double fps = 30.0;          // frame rate of the sequence, 1..1000; t = frame_index / fps
  int step_frame = -1;        // from this frame on the light is (1 + step) times brighter; -1 = off
  double step = 0.0;          // -0.9..2 (lights switched: +-0.4)
  double flicker_hz = 100.0;  // light modulation frequency (mains 50 Hz -> 100 Hz); 1..1000
  double flicker_depth = 0.0;    // light = 1 + depth * cos(2 pi f t); 0 (off)..1
  double exposure_ms = 10.0;     // the flicker is integrated over each row's exposure; 0.01..1000,
                                 // at most one frame period
  double drift_amplitude = 0.0;  // slow exposure drift: 1 + A sin(2 pi t / period); 0 (off)..0.8
  double drift_period_s = 20.0;  // 0.1..1e5
};

// Something on the lens (a finger, dirt, a cable): a dark, blurred ellipse over `share` of one
// camera's image, seen out of focus.
struct LensCoverEffect {
  Camera camera = Camera::kRight;  // kLeft or kRight
  double share = 0.0;              // of the image area covered; 0 (off)..0.9
  cv::Point2d center{0.15, 0.8};   // ellipse centre, as a share of width and height; 0..1 each
  double aspect = 1.3;             // ellipse width / height; 0.2..5
  double opacity = 0.95;           // light blocked at the middle; 0..1
  double blur_px = 15.0;           // edge blur (Gaussian sigma), pixels; 0..200
  cv::Vec3d color{20, 25, 35};     // BGR 8-bit of the cover's own (dim) light; 0..255 each
};

// A camera knocked by a rotation about its centre from a frame on: the image is warped by
// K R K^-1 (a rotation about the camera's y axis moves the centre column by f tan(angle)).
struct BumpEffect {
  Camera camera = Camera::kRight;  // kLeft or kRight
  int from_frame = -1;             // bumped at this frame and after; -1 = off
  cv::Vec3d axis{1.0, 0.0, 0.0};   // rotation axis in the camera frame (x right, y down, z
                                   // forward); non-zero, normalised here
  double angle_deg = 0.0;          // -10..10 (issue 12: 0.5-2)
};

struct SensorEffects {
  LensEffect lens;
  CameraResponse left_camera, right_camera;
  MotionBlurEffect motion_blur;
  RollingShutterEffect rolling_shutter;
  NoiseEffect noise;
  bool bayer = false;       // mosaic (R G / G B) and demosaic
  int bayer_algorithm = 0;  // 0 bilinear (COLOR_BayerBG2BGR), 1 VNG, 2 edge-aware
  int jpeg_quality = 0;     // 0 = off, else 1..100
  double gamma = 2.2;       // the input's encoding: photometry runs on x^gamma; 1..3
  LightingEffect lighting;
  LensCoverEffect cover;
  BumpEffect bump;
  int frame_index = 0;  // the frame of a sequence (lighting, bump); >= 0

  // Throws OptionError naming the field and the value ("lens.vertical_offset_px = 0.7: ...").
  void validate() const;
  // true when apply_sensor_effects would return the input unchanged.
  bool is_identity() const;
};
std::ostream& operator<<(std::ostream& os, const SensorEffects& e);

// Presets at the strength of a typical USB webcam pair, drawn from the seed (each value inside the
// ranges above, most of them well inside): lens k1 -0.3..-0.1, rotation error up to 0.07 deg per
// axis, vertical offset up to 0.4 px, gain ratio 0.85-1.2, white balance +-8%, exposure +-15%,
// vignetting 0.2-0.4, motion blur 0-3 px, readout 20-30 ms with a drift of 0-60 px/s, shot
// 0.1-0.4, read 1-2.5, Bayer (bilinear), JPEG quality 75-92. No lighting change, cover or bump.
SensorEffects realistic_sensor_effects(std::uint64_t seed);

struct SensorEffectsResult {
  cv::Mat left, right;      // 8-bit BGR, the rig's (rectified) size
  double light_gain = 1.0;  // lighting(t) of the frame (middle row), for tests and reports
  double ms = 0.0;          // wall time of apply_sensor_effects
};

// Applies the chain above to an ideal rectified pair of `rig` (a rectified rig: its P1 gives K).
// Throws OptionError for bad options and Error naming the image for empty, non-BGR or mismatched
// images (or masks) and for images not of the rig's size.
SensorEffectsResult apply_sensor_effects(const StereoPair& ideal, const Rig& rig,
                                         const SensorEffects& effects, std::uint64_t seed);

// The effects as a table, where they allow one: when `effects` change each 8-bit value through a
// function of its camera, row and channel only (lighting, exposure, white balance and gain: no
// lens, bump, rolling-shutter shear, motion blur, vignetting, cover, noise, Bayer or JPEG), the
// table of that function [row][channel][level] per camera, read off apply_sensor_effects itself on
// probe pairs whose rows hold the levels 0..255 (one probe, or more for images narrower than 256; a
// level read in two columns must map alike, else nullopt). apply() then gives apply_sensor_effects'
// images byte for byte (tests/testing/sensor_effects_test.cc) at a look-up a value, without
// allocating. The soak's later loops use it (sequence_loop.h).
struct RowToneMap {
  cv::Size size;
  std::vector<std::uint8_t> left, right;  // rows x 3 x 256 each
  // Maps both images in place; they must be CV_8UC3 of `size`.
  void apply(cv::Mat& left_image, cv::Mat& right_image) const;
};
// nullopt when the effects are not such a map.
std::optional<RowToneMap> row_tone_map(const Rig& rig, const SensorEffects& effects);

// The light gain of the sequence at time t_s for a row whose exposure starts at t_s (flicker
// integrated over exposure_ms, step and drift as above). Exposed for tests and documentation.
double lighting_gain(const LightingEffect& lighting, double t_s);

// K R K^-1 of the bump (identity when it is off or the frame is before from_frame).
cv::Matx33d bump_homography(const BumpEffect& bump, const cv::Matx33d& K, int frame_index);

}  // namespace headloc
