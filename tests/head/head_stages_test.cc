// Each stage of HeadLocator::locate on its own (head_stages.h).
#include "headloc/head/head_stages.h"

#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace headloc {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
const Rig kRig = make_rectified_rig({640, 480}, 480, {319.5, 239.5}, 0.12);
const LocatorCamera kCam = LocatorCamera::of(kRig);

// A head-like surface: an ellipsoid cap of half axes (rx, ry) px whose front is at z_front and
// which bulges by relief_m at its centre, on a background at z_back (disparities).
cv::Mat head_disparity(cv::Point2d c, double rx, double ry, double z_front, double relief_m,
                       double z_back) {
  cv::Mat d(480, 640, CV_32FC1, cv::Scalar(static_cast<float>(kCam.fb / z_back)));
  for (int v = 0; v < d.rows; ++v) {
    for (int u = 0; u < d.cols; ++u) {
      const double du = (u - c.x) / rx, dv = (v - c.y) / ry, rho2 = du * du + dv * dv;
      if (rho2 > 1) continue;
      const double z = z_front + relief_m * rho2;  // nearest at the centre
      d.at<float>(v, u) = static_cast<float>(kCam.fb / z);
    }
  }
  return d;
}

TEST(HeadStages, SlicesFollowEquation5AndRunFarToNear) {
  HeadLocatorOptions o;
  const std::vector<HeadSlice> slices = build_slices(kCam, {320, 240}, 2, o);
  ASSERT_GT(slices.size(), 10u);
  for (size_t k = 0; k < slices.size(); ++k) {
    const HeadSlice& sl = slices[k];
    const double head_px = kCam.f * o.head_width_m / sl.z;
    EXPECT_GE(head_px, o.min_head_px);
    EXPECT_LE(head_px, o.max_head_px);
    EXPECT_NEAR(sl.z_far - sl.z_near, o.slice_thickness_m, 1e-9);
    EXPECT_NEAR(sl.d_lo, kCam.fb / sl.z_far, 1e-4);
    if (k > 0) {
      EXPECT_LT(sl.z, slices[k - 1].z);
    }
    EXPECT_GT(sl.model_area, sl.w * sl.h / 3);
  }
  // Fewer slices when the largest head allowed is smaller (near slices dropped).
  o.max_head_px = 100;
  const std::vector<HeadSlice> far = build_slices(kCam, {320, 240}, 2, o);
  EXPECT_LT(far.size(), slices.size());
  EXPECT_GE(far.back().z, kCam.f * o.head_width_m / 100 - 1e-9);
}

// The look-up table against the direct computation: a window is admitted iff its head centre,
// somewhere between the slice's near and far depth on its ray, is within the height range.
TEST(HeadStages, GeometryTableAdmitsExactlyTheHeightRange) {
  HeadLocatorOptions o;
  std::vector<HeadSlice> slices = build_slices(kCam, {320, 240}, 2, o);
  const cv::Vec4d floor(0, -std::cos(0.35), -std::sin(0.35), 2.4);
  const long long admitted = build_geometry_tables(slices, floor, kCam, 2, o);
  long long total = 0, checked = 0;
  const SilhouetteGeometry geo = silhouette_geometry(o);
  for (const HeadSlice& sl : slices) {
    total += sl.positions();
    const int nx = sl.x_max - sl.x_min + 1;
    for (int iy = 0; iy <= sl.y_max - sl.y_min; iy += 7) {
      for (int ix = 0; ix < nx; ix += 11) {
        const double u = ((sl.x_min + ix) + geo.ellipse_cx * sl.w) * 2;
        const double v = ((sl.y_min + iy) + geo.ellipse_cy * sl.h) * 2;
        bool reachable = false;
        for (int k = 0; k <= 40 && !reachable; ++k) {
          const double z = sl.z_near + (sl.z_far - sl.z_near) * k / 40.0;
          const cv::Vec3d p((u - kCam.cx) * z / kCam.f, (v - kCam.cy) * z / kCam.f, z);
          const double h = floor[0] * p[0] + floor[1] * p[1] + floor[2] * p[2] + floor[3];
          reachable = h >= o.min_head_height_m && h <= o.max_head_height_m;
        }
        const bool in_table = sl.admitted[static_cast<size_t>(iy * nx + ix)] != 0;
        EXPECT_EQ(in_table, reachable) << "slice z " << sl.z << " at " << u << "," << v;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 1000);
  EXPECT_LT(admitted, total);
  EXPECT_GT(admitted, total / 20);
}

TEST(HeadStages, GridImagesKeepDepthNearSkinOnly) {
  HeadLocatorOptions o;  // skin grown by 16 px
  cv::Mat disparity(480, 640, CV_32FC1, cv::Scalar(20.0f));
  disparity(cv::Rect(0, 0, 10, 10)).setTo(kInf);
  cv::Mat skin = cv::Mat::zeros(480, 640, CV_8UC1);
  skin(cv::Rect(300, 200, 20, 20)).setTo(255);
  const GridImages g = make_grid_images(disparity, skin, 2, o);
  ASSERT_EQ(g.depth.size(), cv::Size(320, 240));
  EXPECT_EQ(g.depth.at<float>(0, 0), 0.0f);  // invalid -> 0
  EXPECT_EQ(g.depth.at<float>(100, 100), 20.0f);
  EXPECT_EQ(g.skin.at<std::uint8_t>(105, 155), 1);
  EXPECT_EQ(g.skin_depth.at<float>(105, 145), 20.0f);  // 10 grid px (20 px) left of the skin
  EXPECT_EQ(g.skin_depth.at<float>(105, 100), 0.0f);   // far from it
  EXPECT_EQ(g.skin_integral.at<int>(240, 320), 100);   // 10 x 10 grid pixels of skin
  o.skin_filtered_shape = false;
  EXPECT_EQ(make_grid_images(disparity, skin, 2, o).skin_depth.at<float>(105, 100), 20.0f);
}

// The slice search finds the head at its place and slice; without skin the depth-only pass finds
// it with the lower score t C.
// make_grid_images' skin-filtered depth in one pass against the OpenCV steps it replaced (copy,
// dilate, compare, masked setTo), with invalid depths and skin at the borders, for dilations
// of 0 and more.
TEST(HeadStages, GridImagesMatchTheOpenCvSteps) {
  cv::RNG rng(17);
  for (const double dilation : {0.0, 6.0, 30.0}) {
    HeadLocatorOptions o;
    o.skin_filter_dilation_px = dilation;
    cv::Mat disparity(480, 640, CV_32FC1);
    rng.fill(disparity, cv::RNG::UNIFORM, -2.0, 60.0);
    disparity.row(0).setTo(std::numeric_limits<double>::infinity());
    cv::Mat skin = cv::Mat::zeros(480, 640, CV_8UC1);
    for (int k = 0; k < 8; ++k)
      cv::circle(skin, cv::Point(rng.uniform(0, 640), rng.uniform(0, 480)), rng.uniform(1, 50), 255,
                 cv::FILLED);
    skin.col(639).setTo(255);
    const GridImages g = make_grid_images(disparity, skin, 2, o);
    cv::Mat expected;
    g.depth.copyTo(expected);
    cv::Mat keep;
    const int r = static_cast<int>(std::lround(dilation / 2));
    if (r > 0) {
      cv::dilate(g.skin, keep, cv::getStructuringElement(cv::MORPH_RECT, {2 * r + 1, 2 * r + 1}));
    } else {
      keep = g.skin;
    }
    expected.setTo(0.0, keep == 0);
    ASSERT_EQ(g.skin_depth.type(), CV_32FC1);
    EXPECT_EQ(cv::norm(g.skin_depth, expected, cv::NORM_INF), 0.0) << "dilation " << dilation;
    EXPECT_GT(cv::countNonZero(g.skin_depth), 0);
    o.skin_filtered_shape = false;
    const GridImages plain = make_grid_images(disparity, skin, 2, o);
    EXPECT_EQ(cv::norm(plain.skin_depth, plain.depth, cv::NORM_INF), 0.0);
  }
}

TEST(HeadStages, SliceSearchFindsAHeadShapedBlob) {
  HeadLocatorOptions o;
  const cv::Point2d c(320, 200);
  const double z = 2.0, a_px = kCam.f * o.head_width_m / z;
  cv::Mat disparity = head_disparity(c, a_px / 2, 0.4 * kCam.f * o.head_height_m / z, z, 0.05, 6);
  // A neck and shoulders under the head (the silhouette's neck part).
  cv::rectangle(disparity,
                cv::Rect(static_cast<int>(c.x - a_px / 4), static_cast<int>(c.y + 20),
                         static_cast<int>(a_px / 2), 60),
                cv::Scalar(kCam.fb / (z + 0.05)), cv::FILLED);
  cv::Mat skin = cv::Mat::zeros(480, 640, CV_8UC1);
  cv::ellipse(skin, c, {20, 25}, 0, 0, 360, 255, cv::FILLED);
  const std::vector<HeadSlice> slices = build_slices(kCam, {320, 240}, 2, o);
  const GridImages g = make_grid_images(disparity, skin, 2, o);
  const SilhouetteGeometry geo = silhouette_geometry(o);
  const auto best_in = [&](const cv::Mat& depth, const cv::Mat& skin_integral, bool depth_only) {
    SearchCandidate best;
    best.score = -9;
    for (size_t k = 0; k < slices.size(); ++k) {
      std::vector<SearchCandidate> out;
      search_slice(slices[k], static_cast<int>(k), depth, skin_integral, o, depth_only, &out);
      for (const SearchCandidate& s : out) {
        EXPECT_EQ(s.depth_only, depth_only);
        if (s.score > best.score) best = s;
      }
    }
    return best;
  };
  const SearchCandidate with_skin = best_in(g.skin_depth, g.skin_integral, false);
  ASSERT_GT(with_skin.score, o.score_threshold);
  const HeadSlice& sl = slices[static_cast<size_t>(with_skin.slice)];
  EXPECT_LT(std::abs(sl.z - z), o.slice_thickness_m / 2 + 1e-9);
  const cv::Rect box = candidate_box(with_skin, sl, geo, 2);
  EXPECT_LT(cv::norm((box.tl() + box.br()) * 0.5 - cv::Point(c)), 0.25 * a_px) << box;
  // Without skin: the same place, a lower score.
  const GridImages no_skin = make_grid_images(disparity, cv::Mat::zeros(480, 640, CV_8UC1), 2, o);
  const SearchCandidate depth = best_in(no_skin.depth, no_skin.skin_integral, true);
  ASSERT_GT(depth.score, o.depth_only_score_threshold);
  EXPECT_LT(depth.score, with_skin.score);
  EXPECT_LT(cv::norm((candidate_box(depth, slices[static_cast<size_t>(depth.slice)], geo, 2).tl() -
                      box.tl())),
            0.25 * a_px);
  // An empty slice image: nothing searched, nothing found.
  std::vector<SearchCandidate> none;
  const SliceSearchCounts n = search_slice(sl, with_skin.slice, cv::Mat::zeros(240, 320, CV_32FC1),
                                           g.skin_integral, o, false, &none);
  EXPECT_FALSE(n.searched);
  EXPECT_EQ(n.windows_scored, 0);
  EXPECT_TRUE(none.empty());
}

// The score map is filled only where local_maxima reads it when the threshold is above the
// unscored value: the candidates at a threshold are those of a scan of the whole (filled) map,
// at a threshold below every value, that reach it, in the same order. Slices run one after
// another, so a map's buffer often holds the previous slice's scores where it is not filled.
TEST(HeadStages, SliceSearchAtAThresholdIsTheFullScanFiltered) {
  cv::RNG rng(21);
  for (int trial = 0; trial < 6; ++trial) {
    HeadLocatorOptions o;
    o.search_stride = 1 + trial % 3;
    cv::Mat disparity(480, 640, CV_32FC1, cv::Scalar(0));
    for (int k = 0; k < 12; ++k) {
      const double z = rng.uniform(1.0, 5.0);
      const double a = kCam.f * o.head_width_m / z;
      cv::ellipse(disparity, cv::Point(rng.uniform(0, 640), rng.uniform(0, 480)),
                  cv::Size(static_cast<int>(a * rng.uniform(0.3, 1.5)),
                           static_cast<int>(a * rng.uniform(0.3, 2.0))),
                  rng.uniform(0.0, 180.0), 0, 360, cv::Scalar(kCam.fb / z), cv::FILLED);
    }
    cv::Mat skin = cv::Mat::zeros(480, 640, CV_8UC1);
    for (int k = 0; k < 6; ++k)
      cv::circle(skin, cv::Point(rng.uniform(0, 640), rng.uniform(0, 480)), rng.uniform(5, 40), 255,
                 cv::FILLED);
    const std::vector<HeadSlice> slices = build_slices(kCam, {320, 240}, 2, o);
    const GridImages g = make_grid_images(disparity, skin, 2, o);
    HeadLocatorOptions all = o;
    all.score_threshold = all.depth_only_score_threshold = -3;  // below kUnscored: every maximum
    size_t found = 0;
    for (const bool depth_only : {false, true}) {
      const cv::Mat& depth = depth_only ? g.depth : g.skin_depth;
      for (size_t k = 0; k < slices.size(); ++k) {
        std::vector<SearchCandidate> got, every;
        const SliceSearchCounts n = search_slice(slices[k], static_cast<int>(k), depth,
                                                 g.skin_integral, o, depth_only, &got);
        const SliceSearchCounts n_all = search_slice(slices[k], static_cast<int>(k), depth,
                                                     g.skin_integral, all, depth_only, &every);
        EXPECT_EQ(n.windows_scored, n_all.windows_scored);
        const double threshold = depth_only ? o.depth_only_score_threshold : o.score_threshold;
        std::vector<SearchCandidate> expected;
        for (const SearchCandidate& c : every)
          if (c.score >= threshold) expected.push_back(c);
        ASSERT_EQ(got.size(), expected.size()) << "trial " << trial << " slice " << k;
        for (size_t i = 0; i < got.size(); ++i) {
          EXPECT_EQ(got[i].x, expected[i].x);
          EXPECT_EQ(got[i].y, expected[i].y);
          EXPECT_EQ(got[i].score, expected[i].score);
        }
        found += got.size();
      }
    }
    EXPECT_GT(found, 0u) << "trial " << trial;
  }
}

// The one suppression rule: overlap of the smaller box above nms_overlap AND depth within a slice.
// slice_mask against the OpenCV reference it replaced (cv::inRange with the open lower bound, then
// cv::boundingRect): on random depths with 0 (invalid), NaN and values exactly on both bounds, on
// an empty slice, a single pixel at each corner and odd widths.
TEST(HeadStages, SliceMaskMatchesInRangeAndBoundingRect) {
  cv::RNG rng(7);
  const float lo = 20.0f, hi = 24.5f;
  for (int trial = 0; trial < 46; ++trial) {
    const int w = 1 + rng.uniform(0, 97), h = 1 + rng.uniform(0, 61);
    cv::Mat d(h, w, CV_32FC1);
    rng.fill(d, cv::RNG::UNIFORM, 0.0, 40.0);
    const double keep = trial < 10 ? 1.0 : trial < 20 ? 0.02 : 0.0;  // dense, sparse, spots
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        float& v = d.at<float>(y, x);
        const double u = rng.uniform(0.0, 1.0);
        if (u < 0.05)
          v = 0.0f;
        else if (u < 0.08)
          v = std::numeric_limits<float>::quiet_NaN();
        else if (u < 0.11)
          v = lo;
        else if (u < 0.14)
          v = hi;
        else if (u < 0.16)
          v = std::nextafter(lo, kInf);
        else if (u < 0.18)
          v = kInf;
        if ((v > lo && v <= hi) && rng.uniform(0.0, 1.0) >= keep) v = 1.0f;
      }
    if (trial >= 20 && trial < 30) d.at<float>(rng.uniform(0, h), rng.uniform(0, w)) = 22.0f;
    if (trial == 30) d.at<float>(0, 0) = 22.0f;
    if (trial == 31) d.at<float>(h - 1, w - 1) = 22.0f;
    if (trial == 32) d.at<float>(0, w - 1) = d.at<float>(h - 1, 0) = 22.0f;
    // Rows wholly outside the slice (beyond it, at its open lower bound, NaN only), which the
    // row ranges skip.
    if (trial >= 33)
      for (int y = 1; y < h; y += 2)
        d.row(y).setTo(y % 3 == 0 ? 30.0 : y % 3 == 1 ? static_cast<double>(lo) : kNaN);
    cv::Mat expected, got;
    cv::inRange(d, static_cast<double>(std::nextafter(lo, kInf)), static_cast<double>(hi),
                expected);
    const cv::Rect expected_box = cv::boundingRect(expected);
    const cv::Rect box = slice_mask(d, lo, hi, got);
    ASSERT_EQ(got.type(), CV_8UC1);
    ASSERT_EQ(cv::norm(got, expected, cv::NORM_INF), 0.0) << "trial " << trial;
    EXPECT_EQ(box, expected_box) << "trial " << trial << " (" << w << "x" << h << ")";
    // With the rows' value ranges (rows outside the slice skipped): the same mask and box, also
    // on a mask buffer full of stale values.
    const std::vector<cv::Vec2f> rows = row_value_ranges(d);
    for (int y = 0; y < h; ++y) {
      float row_lo = kInf, row_hi = -kInf;
      for (int x = 0; x < w; ++x) {
        const float v = d.at<float>(y, x);
        if (std::isnan(v)) continue;
        row_lo = std::min(row_lo, v);
        row_hi = std::max(row_hi, v);
      }
      ASSERT_EQ(rows[static_cast<size_t>(y)], cv::Vec2f(row_lo, row_hi)) << "row " << y;
    }
    cv::Mat skipped(h, w, CV_8UC1, cv::Scalar(7));
    EXPECT_EQ(slice_mask(d, lo, hi, skipped, &rows), expected_box) << "trial " << trial;
    ASSERT_EQ(cv::norm(skipped, expected, cv::NORM_INF), 0.0) << "trial " << trial;
  }
}

TEST(HeadStages, OneSuppressionRule) {
  HeadLocatorOptions o;  // 0.3 overlap, 0.4 m
  HeadDetection kept;
  kept.box = cv::Rect(100, 100, 40, 50);
  kept.center_left = {0, 0, 3.0};
  const std::vector<HeadDetection> heads = {kept};
  EXPECT_TRUE(overlaps_kept(cv::Rect(110, 110, 40, 50), 3.1, heads, o));   // same head
  EXPECT_FALSE(overlaps_kept(cv::Rect(110, 110, 40, 50), 3.5, heads, o));  // 0.5 m behind
  EXPECT_FALSE(overlaps_kept(cv::Rect(131, 100, 40, 50), 3.0, heads, o));  // 9/40 overlap
  EXPECT_TRUE(overlaps_kept(cv::Rect(125, 100, 40, 50), 3.0, heads, o));   // 15/40 overlap
  // Of the smaller box: a small box inside a big one is suppressed.
  EXPECT_TRUE(overlaps_kept(cv::Rect(120, 120, 10, 10), 3.0, heads, o));
  EXPECT_FALSE(overlaps_kept(cv::Rect(120, 120, 10, 10), 3.0, {}, o));
}

MeasureInput input(const cv::Mat& d, const HeadLocatorOptions& o) {
  return MeasureInput{d, kCam, o, cv::Vec4d(0, -1, 0, 1.9)};
}

// The measurements of a convex head, of a flat board, and of a head whose unmeasured pixels were
// filled with the background (interpolation): on measured pixels only the filled ones do not count.
TEST(HeadStages, MeasurementsOfAHeadAndOfABoard) {
  HeadLocatorOptions o;
  const double z = 2.0, a_px = kCam.f * o.head_width_m / z, b_px = 0.8 * kCam.f * 0.3 / z;
  const cv::Point2d c(320, 200);
  const cv::Rect box(static_cast<int>(c.x - a_px / 2), static_cast<int>(c.y - b_px / 2),
                     static_cast<int>(a_px), static_cast<int>(b_px));
  const float d_lo = static_cast<float>(kCam.fb / (z + 0.3)),
              d_hi = static_cast<float>(kCam.fb / (z - 0.2));
  const cv::Mat head = head_disparity(c, a_px / 2, b_px / 2, z, 0.06, 6);
  const std::optional<HeadMeasurements> m = measure_head(input(head, o), box, [&] {
    HeadSlice sl;
    sl.d_lo = d_lo;
    sl.d_hi = d_hi;
    return sl;
  }());
  ASSERT_TRUE(m);
  EXPECT_LT(cv::norm(m->centre - c), 2.0);
  EXPECT_NEAR(m->z_surface, z + 0.06 * 0.5, 0.03);  // the median of z + 0.06 rho^2
  ASSERT_TRUE(m->relief_fitted);
  EXPECT_NEAR(m->relief_m, 0.06, 0.015);
  EXPECT_GT(m->relief_t, 10);
  EXPECT_NEAR(m->width_ratio, 1.0 / 0.9 * 0.9, 0.25);
  EXPECT_LT(m->side_fill, 0.05);
  EXPECT_LT(m->above_fill, 0.05);

  const cv::Mat board = head_disparity(c, a_px / 2, b_px / 2, z, 0.0, 6);
  const std::optional<HeadMeasurements> flat = measure_centre(input(board, o), box, d_lo, d_hi);
  ASSERT_TRUE(flat);
  HeadMeasurements fm = *flat;
  measure_relief(input(board, o), box, fm);
  ASSERT_TRUE(fm.relief_fitted);
  EXPECT_LT(std::abs(fm.relief_m), 0.003);

  // Every other row of the head unmeasured and filled with the background's disparity: the
  // dense map's width halves; marked invalid (what locate does with the validity mask), the
  // measurements are the full head's.
  cv::Mat filled = head.clone(), measured = head.clone();
  for (int v = 0; v < head.rows; v += 2) {
    filled.row(v).setTo(static_cast<float>(kCam.fb / 6));
    measured.row(v).setTo(kInf);
  }
  HeadMeasurements wf = *m, wm = *m;
  measure_width_and_sides(input(filled, o), wf);
  measure_width_and_sides(input(measured, o), wm);
  EXPECT_NEAR(wm.width_ratio, m->width_ratio, 0.05);
  EXPECT_LT(wf.width_ratio, 0.75 * m->width_ratio);
  measure_relief(input(measured, o), box, wm);
  ASSERT_TRUE(wm.relief_fitted);
  EXPECT_NEAR(wm.relief_m, m->relief_m, 0.01);
  // Too few in-slice pixels: no measurement.
  const cv::Mat nothing(480, 640, CV_32FC1, cv::Scalar(kInf));
  EXPECT_FALSE(measure_centre(input(nothing, o), box, d_lo, d_hi));
}

// A child's head 0.25 m before a wall that lies inside its slice, the candidate window a quarter
// of a head width off to the side (as the search's coarse grid places it): over the whole slice the
// wall pulls the centre sideways and the median depth back (the head is then missed by more than
// 10 cm, head_eval --losses "centre off", or measured on the wall); with centre_front_window_m
// only the head's own front surface counts.
TEST(HeadStages, CentreFromTheFrontSurfaceIgnoresAWallInTheSlice) {
  HeadLocatorOptions o;
  const double z = 2.0, a_px = kCam.f * o.head_width_m / z, b_px = 0.8 * kCam.f * 0.3 / z;
  const cv::Point2d c(320, 200);
  const cv::Rect box(static_cast<int>(c.x - a_px / 4), static_cast<int>(c.y - b_px / 2),
                     static_cast<int>(a_px), static_cast<int>(b_px));
  const float d_lo = static_cast<float>(kCam.fb / (z + 0.3)),
              d_hi = static_cast<float>(kCam.fb / (z - 0.1));
  // A child's head, 0.6 of the model's size: the wall fills most of the model's ellipse.
  const cv::Mat head = head_disparity(c, 0.3 * a_px, 0.3 * b_px, z, 0.06, z + 0.25);
  o.centre_front_window_m = 0;
  const std::optional<HeadMeasurements> whole = measure_centre(input(head, o), box, d_lo, d_hi);
  o.centre_front_window_m = 0.15;
  const std::optional<HeadMeasurements> front = measure_centre(input(head, o), box, d_lo, d_hi);
  ASSERT_TRUE(whole && front);
  EXPECT_GT(whole->z_surface, z + 0.12);                // the wall's depth dominates the median
  EXPECT_NEAR(front->z_surface, z + 0.06 * 0.5, 0.02);  // the head's, as without the wall
  EXPECT_GT(whole->centre.x - c.x, 0.15 * a_px);        // pulled towards the window's centre
  EXPECT_LT(std::abs(front->centre.x - c.x), 0.5 * std::abs(whole->centre.x - c.x));
  // Without anything behind the head the window changes nothing but what is behind it.
  const cv::Mat alone = head_disparity(c, 0.3 * a_px, 0.3 * b_px, z, 0.06, 6);
  const std::optional<HeadMeasurements> alone_front =
      measure_centre(input(alone, o), box, d_lo, d_hi);
  o.centre_front_window_m = 0;
  const std::optional<HeadMeasurements> alone_whole =
      measure_centre(input(alone, o), box, d_lo, d_hi);
  ASSERT_TRUE(alone_front && alone_whole);
  EXPECT_NEAR(alone_front->z_surface, alone_whole->z_surface, 0.01);
  EXPECT_LT(cv::norm(alone_front->centre - alone_whole->centre), 1.0);
}

// A head cut by the image border, on the left and on the right, the candidate window inside the
// image against the border (as the search places it). The centroid of the measured pixels alone
// lies a fifth of a head width or more inside the image and the measured width is half the
// head's; with border_centre the centre is put one half axis from the visible part's far edge,
// and the width is twice that of the visible half.
TEST(HeadStages, AHeadCutByTheBorderKeepsItsCentreAndWidth) {
  HeadLocatorOptions o;
  o.border_centre = true;  // off in the workcell preset (head_eval --border-centre)
  const double z = 2.0, a_px = kCam.f * o.head_width_m / z, b_px = 0.8 * kCam.f * 0.3 / z;
  const float d_lo = static_cast<float>(kCam.fb / (z + 0.3)),
              d_hi = static_cast<float>(kCam.fb / (z - 0.2));
  // The same head inside the image: the reference width.
  const cv::Point2d inside(320, 200);
  const cv::Rect inside_box(static_cast<int>(inside.x - a_px / 2),
                            static_cast<int>(inside.y - b_px / 2), static_cast<int>(a_px),
                            static_cast<int>(b_px));
  const cv::Mat whole_head = head_disparity(inside, a_px / 2, b_px / 2, z, 0.06, 6);
  std::optional<HeadMeasurements> ref =
      measure_centre(input(whole_head, o), inside_box, d_lo, d_hi);
  ASSERT_TRUE(ref);
  EXPECT_EQ(ref->visible_share, 1.0);
  measure_width_and_sides(input(whole_head, o), *ref);
  EXPECT_EQ(ref->centre_offset_share, 1.0);
  o.matching_radius_px = 4;  // a 9 px block
  for (const bool left : {true, false}) {
    SCOPED_TRACE(left ? "left edge" : "right edge");
    HeadLocatorOptions oc = o;
    // On the left the head is cut where the right camera's view of it begins (column d + r:
    // the engine measures nothing left of it), on the right by the image's edge.
    const int border = left ? static_cast<int>(std::ceil(d_hi)) + oc.matching_radius_px : 640;
    const cv::Point2d c(border + (left ? 0.05 : -0.05) * a_px, 200);
    cv::Mat d = head_disparity(c, a_px / 2, b_px / 2, z, 0.06, 6);
    if (left) d.colRange(0, border).setTo(static_cast<double>(kInf));
    // The model's window, inside the image against the border.
    const int x0 = left ? border : border - static_cast<int>(a_px);
    const cv::Rect box(x0, static_cast<int>(c.y - b_px / 2), static_cast<int>(a_px),
                       static_cast<int>(b_px));
    std::optional<HeadMeasurements> m = measure_centre(input(d, oc), box, d_lo, d_hi);
    ASSERT_TRUE(m);
    EXPECT_GT(m->visible_share, 0.3);
    EXPECT_LT(m->visible_share, 0.7);
    EXPECT_LT(std::abs(m->centre.x - c.x), 0.08 * a_px) << m->centre.x << " vs " << c.x;
    EXPECT_LT(std::abs(m->centre.y - c.y), 0.05 * b_px);
    EXPECT_NEAR(m->z_surface, ref->z_surface, 0.01);
    // Cut through its centre: its visible half lies at the whole head's mean depth offset.
    EXPECT_NEAR(m->centre_offset_share, 1.0, 0.1);
    measure_width_and_sides(input(d, oc), *m);
    EXPECT_NEAR(m->width_ratio, ref->width_ratio, 0.15 * ref->width_ratio);
    // Without it (the library's default): the centroid of the visible part, well inside.
    oc.border_centre = false;
    std::optional<HeadMeasurements> plain = measure_centre(input(d, oc), box, d_lo, d_hi);
    ASSERT_TRUE(plain);
    EXPECT_GT(std::abs(plain->centre.x - c.x), 0.15 * a_px);
    EXPECT_EQ(plain->visible_share, 1.0);
    EXPECT_EQ(plain->centre_offset_share, 1.0);
  }
  // Cut beyond its centre where the right camera's view begins: only its rim is measured, which
  // lies nearer its centre's depth (the offset shrinks), and the centre is still found.
  const int cut = static_cast<int>(std::ceil(d_hi)) + o.matching_radius_px;
  const cv::Point2d c(cut - 0.3 * a_px, 200);
  cv::Mat d = head_disparity(c, a_px / 2, b_px / 2, z, 0.06, 6);
  d.colRange(0, cut).setTo(static_cast<double>(kInf));
  const cv::Rect box(cut, static_cast<int>(c.y - b_px / 2), static_cast<int>(a_px),
                     static_cast<int>(b_px));
  std::optional<HeadMeasurements> rim = measure_centre(input(d, o), box, d_lo, d_hi);
  ASSERT_TRUE(rim);
  EXPECT_LT(rim->visible_share, 0.4);
  EXPECT_LT(std::abs(rim->centre.x - c.x), 0.1 * a_px) << rim->centre.x << " vs " << c.x;
  EXPECT_LT(rim->centre_offset_share, 0.8);
  EXPECT_GT(rim->centre_offset_share, 0.2);
}

// A person in metric terms before a wall at z_wall: a head (0.18 m wide, 0.24 m tall) whose front
// is at z_head, centred at pixel c, and a torso 0.44 m wide from 0.25 m below the head centre,
// 5 cm behind the face.
cv::Mat person_disparity(const LocatorCamera& cam, cv::Size size, cv::Point2d c, double z_head,
                         double z_wall) {
  cv::Mat d(size, CV_32FC1);
  for (int v = 0; v < d.rows; ++v) {
    for (int u = 0; u < d.cols; ++u) {
      const double x = (u - c.x) * z_head / cam.f, y = (v - c.y) * z_head / cam.f;
      double z = z_wall;
      if (std::abs(x) < 0.09 && std::abs(y) < 0.12) z = z_head;
      if (std::abs(x) < 0.22 && y > 0.25) z = z_head + 0.05;
      d.at<float>(v, u) = static_cast<float>(cam.fb / z);
    }
  }
  return d;
}

// The shape grid: metric cells (the same values at another focal length and distance), the
// depths relative to the face, and only measured, in-image, reliable pixels read.
TEST(HeadStages, ShapeGridIsMetricAndReadsMeasuredPixelsOnly) {
  constexpr double kDepthTol = 0.02;  // m: the discretisation of the rendered disparity
  HeadLocatorOptions o;
  const auto cell = [](int r, int c) {
    return static_cast<size_t>(r) * kShapeCols + static_cast<size_t>(c);
  };
  HeadMeasurements m;
  m.centre = {320, 180};
  m.z_surface = 2.0;
  const cv::Mat near = person_disparity(kCam, {640, 480}, m.centre, 2.0, 2.8);
  measure_shape(input(near, o), m);
  // Row 1 holds the head (centre column) between the wall (outer columns); rows 4-5 the torso.
  EXPECT_NEAR(m.shape_dz[cell(1, 2)], 0.0, kDepthTol);
  EXPECT_NEAR(m.shape_dz[cell(1, 0)], 0.8, kDepthTol);
  EXPECT_NEAR(m.shape_dz[cell(1, 4)], 0.8, kDepthTol);
  // Row 0's middle: two of its five sample rows hit the crown, the median is the wall's.
  EXPECT_NEAR(m.shape_dz[cell(0, 2)], 0.8, kDepthTol);
  EXPECT_NEAR(m.shape_dz[cell(4, 2)], 0.05, kDepthTol);
  EXPECT_NEAR(m.shape_dz[cell(5, 1)], 0.05, kDepthTol);
  EXPECT_NEAR(m.shape_dz[cell(3, 0)], 0.8, kDepthTol);  // beside the neck: the wall
  for (float share : m.shape_measured) EXPECT_EQ(share, 1.0f);

  // Twice the focal length on a larger image, the person 1.5 m farther, the wall as far behind:
  // the same cells.
  const Rig wide = make_rectified_rig({1280, 960}, 960, {639.5, 479.5}, 0.12);
  const LocatorCamera wide_cam = LocatorCamera::of(wide);
  HeadMeasurements far;
  far.centre = {700, 400};
  far.z_surface = 3.5;
  const cv::Mat far_d = person_disparity(wide_cam, {1280, 960}, far.centre, 3.5, 4.3);
  measure_shape(MeasureInput{far_d, wide_cam, o, std::nullopt}, far);
  for (size_t k = 0; k < static_cast<size_t>(kShapeCells); ++k) {
    EXPECT_NEAR(far.shape_dz[k], m.shape_dz[k], kDepthTol) << "cell " << k;
    EXPECT_EQ(far.shape_measured[k], m.shape_measured[k]) << "cell " << k;
  }

  // The wall 5 m behind: clamped to 1 m.
  HeadMeasurements deep = m;
  measure_shape(input(person_disparity(kCam, {640, 480}, m.centre, 2.0, 7.0), o), deep);
  EXPECT_EQ(deep.shape_dz[cell(1, 0)], 1.0f);

  // Unmeasured pixels (the chest rows marked invalid, as locate does with the validity mask) are
  // not read: the bottom row is unmeasured, its depth 0.
  cv::Mat holes = near.clone();
  const int chest_top = static_cast<int>(std::ceil(m.centre.y + 0.4667 * kCam.f / 2.0));
  holes.rowRange(chest_top, holes.rows).setTo(static_cast<double>(kInf));
  HeadMeasurements hm = m;
  measure_shape(input(holes, o), hm);
  for (int c = 0; c < kShapeCols; ++c) {
    EXPECT_EQ(hm.shape_measured[cell(5, c)], 0.0f) << c;
    EXPECT_EQ(hm.shape_dz[cell(5, c)], 0.0f) << c;
    EXPECT_EQ(hm.shape_measured[cell(4, c)], 1.0f) << c;
  }

  // Cut by the image border and the unreliable left columns: those samples are unmeasured.
  HeadMeasurements edge = m;
  edge.centre = {60, 180};
  o.unreliable_left_px = 40;
  measure_shape(input(person_disparity(kCam, {640, 480}, edge.centre, 2.0, 2.8), o), edge);
  // Column 0 spans -12..17 px: all left of column 40 (or outside the image).
  for (int r = 0; r < kShapeRows; ++r) EXPECT_EQ(edge.shape_measured[cell(r, 0)], 0.0f) << r;
  EXPECT_EQ(edge.shape_measured[cell(1, 2)], 1.0f);
  EXPECT_NEAR(edge.shape_dz[cell(1, 2)], 0.0, kDepthTol);
  // Column 1 (17..46 px) straddles column 40: one of its five sample columns is measured.
  EXPECT_FLOAT_EQ(edge.shape_measured[cell(1, 1)], 0.2f);
}

// The body strip under a head: full for a head on a body, empty for a face in the air, unknown
// (1) when unmeasured.
TEST(HeadStages, BodyStripUnderTheHead) {
  HeadLocatorOptions o;
  HeadMeasurements m;
  m.centre = {320, 150};
  m.z_surface = 2.0;
  cv::Mat room(480, 640, CV_32FC1, cv::Scalar(static_cast<float>(kCam.fb / 6)));
  measure_below(input(room, o), m);
  EXPECT_LT(m.below_fill, 0.05);
  cv::Mat body = room.clone();
  body(cv::Rect(250, 150, 140, 200)).setTo(static_cast<float>(kCam.fb / 2.1));
  measure_below(input(body, o), m);
  EXPECT_GT(m.below_fill, 0.95);
  const cv::Mat unmeasured(480, 640, CV_32FC1, cv::Scalar(kInf));
  measure_below(input(unmeasured, o), m);
  EXPECT_EQ(m.below_fill, 1.0);
}

// The level-surface measurement: a box top at the head's height beside it fills the ring; air
// beside the head (a far wall) does not; without a floor it is not measured.
TEST(HeadStages, LevelSurfaceBesideTheHead) {
  HeadLocatorOptions o;
  // Camera looking horizontally (floor 1.9 m below: up = -y); a head centre 3 m away and 0.5 m
  // under the camera (1.4 m above the floor), at image row 319.5.
  HeadMeasurements m;
  m.centre = {320, 319.5};
  m.z_surface = 3.0;
  const cv::Vec3d c3(0, 0.5, 3.0);
  // A wall 6 m away everywhere: nothing at the head's height within 0.32 m.
  cv::Mat air(480, 640, CV_32FC1, cv::Scalar(static_cast<float>(kCam.fb / 6)));
  measure_level(input(air, o), c3, m);
  EXPECT_LT(m.level_share, 0.001);
  // A level top 4 cm below the centre, 2.6 to 3.4 m deep, across the whole width.
  cv::Mat top = air.clone();
  for (int v = 241; v < 480; ++v) {
    const double y = (v - kCam.cy) / kCam.f;  // the ray's slope down
    const double z = 0.54 / y;                // where it meets the plane y = 0.54 m
    if (z >= 2.6 && z <= 3.4) top.row(v).setTo(static_cast<float>(kCam.fb / z));
  }
  measure_level(input(top, o), c3, m);
  EXPECT_GT(m.level_share, o.max_level_share);
  MeasureInput no_floor = input(top, o);
  no_floor.floor.reset();
  measure_level(no_floor, c3, m);
  EXPECT_EQ(m.level_share, 0.0);
}

// The decision: each test rejects with its own name, in the documented order; the height test
// only with a floor.
TEST(HeadStages, DecisionNamesTheFailedTest) {
  const HeadLocatorOptions o;
  HeadDetection ok;
  ok.correlation = 0.8;
  ok.skin_share = 0.3;
  ok.width_ratio = 1.0;
  ok.side_fill = 0.1;
  ok.above_fill = 0.0;
  ok.below_fill = 0.9;
  ok.level_share = 0.0;
  ok.height_m = 1.6;
  ok.relief_m = 0.05;
  ok.relief_t = 10;
  EXPECT_EQ(decide_shape(ok, true, o), Rejection::kNone);
  EXPECT_EQ(decide_relief(ok, true, 0.1, o), Rejection::kNone);
  const auto with = [&](auto change) {
    HeadDetection h = ok;
    change(h);
    return decide_shape(h, true, o);
  };
  EXPECT_EQ(with([](HeadDetection& h) { h.correlation = 0.4; }), Rejection::kScore);
  EXPECT_EQ(with([](HeadDetection& h) { h.skin_share = 0.9; }), Rejection::kScore);
  EXPECT_EQ(with([](HeadDetection& h) { h.width_ratio = 2; }), Rejection::kSize);
  EXPECT_EQ(with([](HeadDetection& h) { h.side_fill = 0.6; }), Rejection::kOnSurface);
  EXPECT_EQ(with([](HeadDetection& h) { h.below_fill = 0.1; }), Rejection::kNoBody);
  EXPECT_EQ(with([](HeadDetection& h) { h.above_fill = 0.5; }), Rejection::kCovered);
  EXPECT_EQ(with([](HeadDetection& h) { h.height_m = 0.3; }), Rejection::kHeight);
  EXPECT_EQ(with([](HeadDetection& h) { h.level_share = 0.5; }), Rejection::kLevel);
  // A crouching or kneeling person's head (0.7-1.3 m) is within the range.
  EXPECT_EQ(with([](HeadDetection& h) { h.height_m = 0.75; }), Rejection::kNone);
  // Order: size is tested before the side strips.
  EXPECT_EQ(with([](HeadDetection& h) { h.width_ratio = 2, h.side_fill = 0.6; }), Rejection::kSize);
  // Without a floor there is no height gate.
  HeadDetection low = ok;
  low.height_m = 0.3;
  EXPECT_EQ(decide_shape(low, false, o), Rejection::kNone);
  HeadDetection flat = ok;
  flat.relief_m = 0.002;
  EXPECT_EQ(decide_relief(flat, true, 0.1, o), Rejection::kFlat);
  EXPECT_EQ(decide_relief(ok, false, 0.1, o), Rejection::kFlat);
  EXPECT_EQ(decide_relief(ok, true, 0.5, o), Rejection::kTooDeep);
  // Names and counters agree with HeadDetection::rejected_by and HeadRejections.
  EXPECT_STREQ(rejection_name(Rejection::kNoBody), "no body");
  EXPECT_STREQ(rejection_name(Rejection::kLevel), "beside a level surface");
  HeadRejections counts;
  count_rejection(counts, Rejection::kHeight);
  count_rejection(counts, Rejection::kNone);
  EXPECT_EQ(counts.height, 1);
  EXPECT_EQ(counts.score, 0);
}

TEST(HeadStages, InsideAnAcceptedHead) {
  HeadDetection h;
  h.box = cv::Rect(100, 100, 40, 50);
  h.center_left = {0, 0, 3.0};
  EXPECT_TRUE(inside_an_accepted_head({120, 120}, 3.1, {h}));
  EXPECT_FALSE(inside_an_accepted_head({120, 120}, 3.5, {h}));
  EXPECT_FALSE(inside_an_accepted_head({160, 120}, 3.0, {h}));
}

}  // namespace
}  // namespace headloc
