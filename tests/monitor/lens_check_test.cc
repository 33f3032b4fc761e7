// The partly-covered-lens check (lens_check.h) on synthetic stereo pairs built here: a textured
// far cell seen by both cameras with a disparity, optional near objects with a larger one, and a
// blurred ellipse over one camera (dark, or bright as a smear lit from the side). A cover must be
// found on either camera; a light step on both, a gain difference between the cameras, and a
// person close to the cameras (disparity up to 110 px) must not be.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/monitor/faults.h"
#include "headloc/monitor/lens_check.h"

namespace headloc {
namespace {

constexpr int kWidth = 640, kHeight = 480;
constexpr int kFarDisparity = 24;  // px: the cell about 2.4 m away at f 480 px, B 0.12 m

// Smoothed uniform noise, mean about `mean`, contrast about +-`amplitude` grey levels.
cv::Mat texture(cv::Size size, std::uint64_t seed, double mean, double amplitude,
                double sigma = 1.5) {
  cv::Mat noise(size, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, -1.0, 1.0);
  cv::GaussianBlur(noise, noise, cv::Size(), sigma);
  cv::Scalar m, sd;
  cv::meanStdDev(noise, m, sd);
  cv::Mat out;
  noise.convertTo(out, CV_8U, amplitude / (2 * sd[0]), mean - amplitude * m[0] / (2 * sd[0]));
  cv::Mat bgr;
  cv::cvtColor(out, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

// A layer of the scene: a picture seen in the left image over columns [x0, x0 + width) and rows
// [y0, y0 + height), at one disparity (left x is right x - d).
struct Layer {
  cv::Mat picture;  // width x height, BGR
  int x0 = 0, y0 = 0, disparity = 0;
};

struct Pair {
  cv::Mat left, right;
};

// Far to near: each layer is pasted into the left image at x0 and into the right at x0 - d.
Pair render(const std::vector<Layer>& layers) {
  Pair p{cv::Mat(kHeight, kWidth, CV_8UC3, cv::Scalar::all(0)),
         cv::Mat(kHeight, kWidth, CV_8UC3, cv::Scalar::all(0))};
  for (const Layer& l : layers)
    for (int side = 0; side < 2; ++side) {
      cv::Mat& image = side == 0 ? p.left : p.right;
      const int x = side == 0 ? l.x0 : l.x0 - l.disparity;
      const cv::Rect in_image =
          cv::Rect(x, l.y0, l.picture.cols, l.picture.rows) & cv::Rect(0, 0, kWidth, kHeight);
      if (in_image.empty()) continue;
      l.picture(in_image - cv::Point(x, l.y0)).copyTo(image(in_image));
    }
  return p;
}

// The far cell: a textured picture wider than the image, so that both cameras see it whole.
Layer far_cell(std::uint64_t seed) {
  return {texture({kWidth + 2 * kFarDisparity, kHeight}, seed, 120, 60), -kFarDisparity, 0,
          kFarDisparity};
}

Pair cell(std::uint64_t seed) { return render({far_cell(seed)}); }

// An out-of-focus ellipse over `share` of the image at (cx, cy) (shares of width and height):
// colour blended with the image by alpha = opacity inside, blurred edge.
void cover(cv::Mat& image, double share, double cx, double cy, cv::Scalar colour,
           double opacity = 0.95, double blur_px = 15) {
  const double area = share * kWidth * kHeight, aspect = 1.3;
  const double b = std::sqrt(area / (CV_PI * aspect)), a = b * aspect;
  cv::Mat alpha = cv::Mat::zeros(image.size(), CV_32F);
  cv::ellipse(alpha, cv::Point2d(cx * kWidth, cy * kHeight), cv::Size2d(a, b), 0, 0, 360,
              cv::Scalar(opacity), cv::FILLED, cv::LINE_AA);
  cv::GaussianBlur(alpha, alpha, cv::Size(), blur_px);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      const double w = static_cast<double>(alpha.at<float>(y, x));
      cv::Vec3b& p = image.at<cv::Vec3b>(y, x);
      for (int k = 0; k < 3; ++k)
        p[k] = cv::saturate_cast<std::uint8_t>((1 - w) * p[k] + w * colour[k]);
    }
}

const cv::Scalar kDark(20, 25, 35), kBright(210, 205, 200);

cv::Mat scaled(const cv::Mat& image, double gain) {
  cv::Mat out;
  image.convertTo(out, -1, gain);
  return out;
}

TEST(LensCheck, ADarkCoverOnTheLeftLensIsFoundOnTheLeftOnly) {
  const LensCheckOptions o;
  for (std::uint64_t seed : {1, 2, 3}) {
    Pair p = cell(seed);
    cover(p.left, 0.2, 0.3, 0.6, kDark);
    const LensObstruction r = find_lens_obstruction(p.left, p.right, o);
    EXPECT_GE(r.share[0], 0.12) << "seed " << seed << ": " << r;
    EXPECT_EQ(r.obstructed[1], 0) << "seed " << seed << ": " << r;
  }
}

TEST(LensCheck, ABrightBlurredCoverOnTheRightLensIsFoundByItsTexture) {
  const LensCheckOptions o;
  for (std::uint64_t seed : {4, 5, 6}) {
    Pair p = cell(seed);
    cover(p.right, 0.2, 0.7, 0.4, kBright, 0.9, 25);
    const LensObstruction r = find_lens_obstruction(p.left, p.right, o);
    EXPECT_GE(r.share[1], 0.1) << "seed " << seed << ": " << r;
    EXPECT_GT(r.by_texture[1], 0) << r;
    // The left camera looks darker than the smear at every shift, so some of its tiles count as
    // dark; the fault names the camera with the larger share.
    EXPECT_GT(r.share[1], 2 * r.share[0]) << "seed " << seed << ": " << r;
    EXPECT_EQ(r.by_texture[0], 0) << "seed " << seed << ": " << r;
  }
}

// A cover of about 10% of the image (blurred edge included) is enough; one of 2% is below the
// share (a speck of dust is not a fault).
TEST(LensCheck, TheShareCoveredDecides) {
  const LensCheckOptions o;
  Pair p = cell(7), q = cell(7);
  cover(p.left, 0.12, 0.5, 0.5, kDark);
  cover(q.left, 0.02, 0.5, 0.5, kDark);
  EXPECT_GE(find_lens_obstruction(p.left, p.right, o).share[0], o.min_share);
  EXPECT_LT(find_lens_obstruction(q.left, q.right, o).share[0], o.min_share);
}

// Both cameras see the same light: a step of +-40% (with clipping) changes nothing, nor does one
// camera running at 0.6x the other's exposure.
TEST(LensCheck, ALightStepOnBothOrAGainDifferenceIsNoObstruction) {
  const LensCheckOptions o;
  for (std::uint64_t seed : {8, 9}) {
    const Pair p = cell(seed);
    for (double gain : {1.4, 0.6, 2.0}) {
      const LensObstruction r =
          find_lens_obstruction(scaled(p.left, gain), scaled(p.right, gain), o);
      EXPECT_EQ(r.obstructed[0] + r.obstructed[1], 0) << "gain " << gain << ": " << r;
    }
    const LensObstruction r = find_lens_obstruction(p.left, scaled(p.right, 0.6), o);
    EXPECT_EQ(r.obstructed[0] + r.obstructed[1], 0) << r;
  }
}

// A person 0.5 m from the cameras (disparity 110 px) fills a third of the width: a textured
// body, a flat dark shirt and a flat bright face, each shifted by the large disparity between the
// views, in front of the far cell.
TEST(LensCheck, APersonCloseToTheCamerasIsNoObstruction) {
  const LensCheckOptions o;
  for (std::uint64_t seed : {10, 11}) {
    std::vector<Layer> layers = {far_cell(seed)};
    layers.push_back({texture({200, 300}, seed + 100, 90, 50), 300, 180, 110});
    layers.push_back({cv::Mat(200, 180, CV_8UC3, cv::Scalar(40, 35, 30)), 330, 230, 110});
    layers.push_back({cv::Mat(90, 80, CV_8UC3, cv::Scalar(150, 170, 200)), 380, 80, 100});
    const Pair p = render(layers);
    const LensObstruction r = find_lens_obstruction(p.left, p.right, o);
    EXPECT_LT(std::max(r.share[0], r.share[1]), o.min_share) << "seed " << seed << ": " << r;
    EXPECT_LE(r.obstructed[0] + r.obstructed[1], 2) << "seed " << seed << ": " << r;
  }
}

// The column-sum kernel and the plain summation give the same tiles and ratios.
TEST(LensCheck, TheKernelAgreesWithTheReference) {
  for (int trial = 0; trial < 6; ++trial) {
    Pair p = cell(100 + trial);
    cover(trial % 2 ? p.right : p.left, 0.05 + 0.05 * trial, 0.2 + 0.1 * trial, 0.5,
          trial % 3 ? kDark : kBright);
    LensCheckOptions o;
    o.tile_px = trial % 2 ? 40 : 48;
    o.stride = trial % 3 == 0 ? 4 : 3;
    o.max_shift_px = 32 * (trial + 1);
    const LensObstruction a = find_lens_obstruction(p.left, p.right, o);
    const LensObstruction b = find_lens_obstruction_reference(p.left, p.right, o);
    EXPECT_EQ(a.tiles, b.tiles);
    for (int side = 0; side < 2; ++side) {
      EXPECT_EQ(a.obstructed[side], b.obstructed[side]) << "trial " << trial;
      EXPECT_EQ(a.by_texture[side], b.by_texture[side]) << "trial " << trial;
      EXPECT_EQ(a.least_texture_ratio[side], b.least_texture_ratio[side]) << "trial " << trial;
      EXPECT_EQ(a.gain[side], b.gain[side]) << "trial " << trial;
    }
  }
}

// No persistence on the way up (the first covered pair raises); held for clear_frames clean
// pairs on the way down.
TEST(LensCheck, RaisedOnTheFirstCoveredPairAndHeldForClearFrames) {
  LensCheckOptions o;
  o.clear_frames = 5;
  LensCheck check(o);
  const Pair clean = cell(12);
  Pair covered = clean;
  covered.left = clean.left.clone();
  cover(covered.left, 0.25, 0.4, 0.5, kDark);
  for (int i = 0; i < 3; ++i) EXPECT_FALSE(check.update(clean.left, clean.right));
  const std::optional<Fault> f = check.update(covered.left, covered.right);
  ASSERT_TRUE(f);
  EXPECT_EQ(f->code, FaultCode::kLensObstructed);
  EXPECT_NE(f->detail.find("left lens obstructed"), std::string::npos) << f->detail;
  for (int i = 1; i < o.clear_frames; ++i)
    EXPECT_TRUE(check.update(clean.left, clean.right)) << "clean pair " << i;
  EXPECT_FALSE(check.update(clean.left, clean.right));
  EXPECT_FALSE(check.raised());
}

TEST(LensCheck, TheFrameDetectorReportsItAndLeavesABlackCameraToTheBlackCheck) {
  FaultOptions o;
  o.frozen_frames = 0;
  FrameFaultDetector d(o);
  Pair p = cell(13);
  cover(p.right, 0.3, 0.6, 0.5, kDark);
  FrameFaultDetector::Input in{&p.left, &p.right, 0, 0, 0};
  const std::uint32_t bits = fault_bits(d.check_frame(in));
  EXPECT_EQ(bits, static_cast<std::uint32_t>(FaultCode::kLensObstructed));
  EXPECT_GT(d.lens().share[1], o.lens_check.min_share);

  FrameFaultDetector black(o);
  const cv::Mat dark = texture({kWidth, kHeight}, 15, 4, 4);  // noisy, so no repeated rows
  FrameFaultDetector::Input b{&dark, &p.right, 0, 0, 0};
  EXPECT_EQ(fault_bits(black.check_frame(b)), static_cast<std::uint32_t>(FaultCode::kLeftBlack));

  o.lens_check.enabled = false;
  FrameFaultDetector off(o);
  EXPECT_EQ(fault_bits(off.check_frame(in)), 0u);
}

// A rig whose cameras are turned about their optical axes by a1 and a2 (radians) before
// rectification: the rectified images are the scene as the tests above draw it; the raw ones
// each camera's image turned, as a real rig's are (the OAK-D of docs/monitor.md: 1.1 deg).
struct TurnedRig {
  Rig rig;
  Pair raw;
};

cv::Matx33d turn(double a) {
  return {std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1};
}

// The raw image whose rectification (K, no distortion, R, P) is `rectified`: raw pixel x shows
// rectified pixel P R K^-1 x.
cv::Mat raw_from_rectified(const cv::Mat& rectified, const Rig& rig, int side) {
  const cv::Matx33d camera = side == 0 ? rig.K1 : rig.K2;
  const cv::Matx33d rotation = side == 0 ? rig.R1 : rig.R2;
  cv::Mat mx, my, out;
  cv::initUndistortRectifyMap(cv::Mat((side == 0 ? rig.P1 : rig.P2).get_minor<3, 3>(0, 0)),
                              cv::noArray(), cv::Mat(rotation.t()), cv::Mat(camera),
                              rectified.size(), CV_32FC1, mx, my);
  cv::remap(rectified, out, mx, my, cv::INTER_LINEAR, cv::BORDER_REFLECT);
  return out;
}

TurnedRig turned(const Pair& rectified, double a1, double a2) {
  TurnedRig t;
  t.rig = make_rectified_rig({kWidth, kHeight}, 480, {kWidth / 2.0, kHeight / 2.0}, 0.12);
  t.rig.R1 = turn(a1);
  t.rig.R2 = turn(a2);
  t.raw = {raw_from_rectified(rectified.left, t.rig, 0),
           raw_from_rectified(rectified.right, t.rig, 1)};
  return t;
}

// The far cell in bands of tile height, textured and flat by turns: where the raw rows of the
// two cameras part, a flat band of one camera meets the textured edge of the other's.
Pair banded_cell(std::uint64_t seed) {
  Layer far = far_cell(seed);
  for (int y = 40; y < kHeight; y += 80)
    far.picture.rowRange(y, y + 40).setTo(cv::Scalar::all(120));
  return render({far});
}

constexpr double kDeg = CV_PI / 180;

// The right camera turned by 1.2 deg against the left (up to 6.7 rows apart at the edges):
// compared on the raw rows, the flat bands near the edges read as covers; on the rig's rectified
// grid nothing does, and a real cover is still found.
TEST(LensCheck, ARigTurnedBetweenItsCamerasIsComparedOnItsRectifiedRows) {
  const LensCheckOptions o;
  for (std::uint64_t seed : {21, 22}) {
    const TurnedRig t = turned(banded_cell(seed), 0.0, 1.2 * kDeg);
    const LensGrid grid = rectified_lens_grid(t.rig, o.stride);
    const LensObstruction raw = find_lens_obstruction(t.raw.left, t.raw.right, o);
    const LensObstruction rect = find_lens_obstruction(t.raw.left, t.raw.right, o, &grid);
    EXPECT_GE(std::max(raw.share[0], raw.share[1]), o.min_share) << "seed " << seed << ": " << raw;
    EXPECT_EQ(rect.obstructed[0] + rect.obstructed[1], 0) << "seed " << seed << ": " << rect;

    Pair covered = banded_cell(seed);
    cover(covered.left, 0.15, 0.35, 0.5, kDark);
    const TurnedRig c = turned(covered, 0.0, 1.2 * kDeg);
    const LensObstruction found = find_lens_obstruction(c.raw.left, c.raw.right, o, &grid);
    EXPECT_GE(found.share[0], o.min_share) << "seed " << seed << ": " << found;
    // (the cover lowers the left camera's grey in the gain, so a tile or two of the right's may
    // read darker; the fault names the left)
    EXPECT_LT(found.share[1], o.min_share) << "seed " << seed << ": " << found;
  }
}

// On the rectified grid of an untouched rig the samples are the raw grid's: the same verdicts.
TEST(LensCheck, TheGridOfARigWithoutTurnOrDistortionIsTheRawGrid) {
  const LensCheckOptions o;
  const Rig rig = make_rectified_rig({kWidth, kHeight}, 480, {kWidth / 2.0, kHeight / 2.0}, 0.12);
  const LensGrid grid = rectified_lens_grid(rig, o.stride);
  Pair p = cell(23);
  cover(p.right, 0.2, 0.6, 0.5, kDark);
  const LensObstruction a = find_lens_obstruction(p.left, p.right, o);
  const LensObstruction b = find_lens_obstruction(p.left, p.right, o, &grid);
  for (int side = 0; side < 2; ++side) {
    EXPECT_EQ(a.obstructed[side], b.obstructed[side]);
    EXPECT_EQ(a.least_texture_ratio[side], b.least_texture_ratio[side]);
    EXPECT_EQ(a.gain[side], b.gain[side]);
  }
  EXPECT_GT(b.share[1], o.min_share);
}

// The right camera turned by 4 deg: the corners of its rectified view come from outside its raw
// image. Those samples are unmeasured, so its corner tiles are not judged (read as black they
// would be darker than the left camera's), and they are no candidate for the left's tiles.
TEST(LensCheck, SamplesFromOutsideTheRawImageAreNotJudged) {
  const LensCheckOptions o;
  const TurnedRig t = turned(cell(24), 0.0, 4 * kDeg);
  const LensGrid grid = rectified_lens_grid(t.rig, o.stride);
  int outside = 0;
  for (int r = 0; r < grid.map[1].rows; ++r)
    for (int c = 0; c < grid.map[1].cols; ++c) {
      outside += grid.map[1].at<cv::Point>(r, c).x < 0;
    }
  EXPECT_GT(outside, 100);  // the test needs a view that reaches outside
  const LensObstruction r = find_lens_obstruction(t.raw.left, t.raw.right, o, &grid);
  EXPECT_EQ(r.obstructed[0] + r.obstructed[1], 0) << r;
  for (int trial = 0; trial < 3; ++trial) {  // and the kernel agrees with the reference there
    Pair p = cell(30 + trial);
    cover(trial % 2 ? p.right : p.left, 0.1 + 0.05 * trial, 0.3 + 0.2 * trial, 0.5, kDark);
    const TurnedRig q = turned(p, -0.3 * kDeg * trial, 2 * kDeg);
    const LensGrid g = rectified_lens_grid(q.rig, o.stride);
    const LensObstruction a = find_lens_obstruction(q.raw.left, q.raw.right, o, &g);
    const LensObstruction b = find_lens_obstruction_reference(q.raw.left, q.raw.right, o, &g);
    for (int side = 0; side < 2; ++side) {
      EXPECT_EQ(a.obstructed[side], b.obstructed[side]) << "trial " << trial;
      EXPECT_EQ(a.least_texture_ratio[side], b.least_texture_ratio[side]) << "trial " << trial;
      EXPECT_EQ(a.gain[side], b.gain[side]) << "trial " << trial;
    }
  }
}

// LensCheck and the frame detector take the rig; a pair of another size falls back to the raw
// grid (the frame checks name it), a grid of another stride or size is refused.
TEST(LensCheck, TheCheckUsesTheRigsGridWhereThePairFitsIt) {
  const LensCheckOptions o;
  Pair covered = banded_cell(25);
  const TurnedRig clean = turned(covered, 0.0, 1.2 * kDeg);
  LensCheck with_rig(o, &clean.rig), without(o);
  EXPECT_FALSE(with_rig.update(clean.raw.left, clean.raw.right));
  EXPECT_TRUE(without.update(clean.raw.left, clean.raw.right));
  FaultOptions fo;
  fo.frozen_frames = 0;
  FrameFaultDetector detector(fo, &clean.rig);
  FrameFaultDetector::Input in{&clean.raw.left, &clean.raw.right, 0, 0, 0};
  EXPECT_EQ(
      fault_bits(detector.check_frame(in)) & static_cast<std::uint32_t>(FaultCode::kLensObstructed),
      0u);
  cv::Mat small_l, small_r;
  cv::resize(clean.raw.left, small_l, {kWidth / 2, kHeight / 2});
  cv::resize(clean.raw.right, small_r, {kWidth / 2, kHeight / 2});
  EXPECT_NO_THROW(with_rig.update(small_l, small_r));
  const LensGrid grid = rectified_lens_grid(clean.rig, o.stride);
  EXPECT_THROW(find_lens_obstruction(small_l, small_r, o, &grid), Error);
  LensCheckOptions other = o;
  other.stride = 2;
  EXPECT_THROW(find_lens_obstruction(clean.raw.left, clean.raw.right, other, &grid), Error);
  EXPECT_THROW(rectified_lens_grid(clean.rig, 0), OptionError);
}

TEST(LensCheck, FaultCodeBitAndName) {
  EXPECT_EQ(static_cast<std::uint32_t>(FaultCode::kLensObstructed), 1u << 18);
  EXPECT_EQ(to_string(FaultCode::kLensObstructed), "lens_obstructed");
}

TEST(LensCheck, OptionsAndImagesNameWhatIsWrong) {
  auto message = [](const LensCheckOptions& o) {
    try {
      o.validate();
    } catch (const OptionError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  LensCheckOptions o;
  o.texture_ratio = 1.5;
  EXPECT_NE(message(o).find("lens_check.texture_ratio"), std::string::npos) << message(o);
  o = {};
  o.tile_px = 8;
  EXPECT_NE(message(o).find("lens_check.tile_px"), std::string::npos) << message(o);
  o = {};
  o.min_share = 0;
  EXPECT_NE(message(o).find("lens_check.min_share"), std::string::npos) << message(o);
  o = {};
  o.clear_frames = 0;
  EXPECT_NE(message(o).find("lens_check.clear_frames"), std::string::npos) << message(o);
  const Pair p = cell(14);
  const cv::Mat small(240, 320, CV_8UC3, cv::Scalar::all(100));
  EXPECT_THROW(find_lens_obstruction(p.left, small, {}), Error);
  EXPECT_THROW(find_lens_obstruction(cv::Mat(), p.right, {}), Error);
}

}  // namespace
}  // namespace headloc
