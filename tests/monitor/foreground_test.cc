#include "headloc/monitor/foreground.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
constexpr float kInf = std::numeric_limits<float>::infinity();

fs::path temp_dir() {
  fs::path p = fs::temp_directory_path() / ("headloc_fg_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

TEST(BackgroundLearner, MedianPerSampleAndUnknownWhereRarelyValid) {
  PresenceOptions o;
  o.stride = 2;
  BackgroundLearner l(o);
  for (float v : {10.f, 30.f, 20.f}) {
    cv::Mat d(4, 4, CV_32F, cv::Scalar(static_cast<double>(v)));
    d.at<float>(0, 2) = v == 10.f ? 5.f : kInf;  // valid in 1 of 3 frames
    l.add(d);
  }
  const BackgroundModel m = l.finish();
  ASSERT_EQ(m.disparity.size(), cv::Size(2, 2));
  EXPECT_EQ(m.disparity.at<float>(0, 0), 20.f);
  EXPECT_EQ(m.disparity.at<float>(0, 1), kInf);
  EXPECT_EQ(m.frames, 3);
  EXPECT_THROW(l.add(cv::Mat(5, 4, CV_32F, cv::Scalar(1))), Error);
  EXPECT_THROW(BackgroundLearner(o).finish(), Error);
}

TEST(Background, FileRoundTripAndMalformedFiles) {
  const fs::path dir = temp_dir();
  BackgroundModel m;
  m.image_size = {9, 5};
  m.stride = 4;
  m.frames = 7;
  m.disparity = cv::Mat(2, 3, CV_32F, cv::Scalar(12.5));
  m.disparity.at<float>(1, 2) = kInf;
  write_background(m, dir / "bg.yml");
  const BackgroundModel r = read_background(dir / "bg.yml");
  EXPECT_EQ(r.image_size, m.image_size);
  EXPECT_EQ(r.stride, 4);
  EXPECT_EQ(r.frames, 7);
  EXPECT_EQ(r.disparity.at<float>(0, 0), 12.5f);
  EXPECT_EQ(r.disparity.at<float>(1, 2), kInf);
  auto message = [&](const std::string& text) {
    std::ofstream(dir / "bad.yml") << text;
    try {
      read_background(dir / "bad.yml");
    } catch (const FileError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message("%YAML:1.0\nimage_width: 9\n").find("'image_height'"), std::string::npos);
  EXPECT_NE(message("%YAML:1.0\nimage_width: 9\nimage_height: 5\nstride: 4\nframes: 1\n")
                .find("'disparity' must be a 2x3"),
            std::string::npos);
  EXPECT_NE(message("not: [yaml").find("bad.yml"), std::string::npos);
  EXPECT_NE(message("").find("bad.yml"), std::string::npos);
  try {
    read_background(dir / "none.yml");
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("--learn-background"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

// A box of points standing on the floor in front of a flat background wall.
TEST(Foreground, APersonSizedColumnIsOneBlobWithItsVolume) {
  const Rig rig = make_rectified_rig({320, 240}, 240, {160, 120}, 0.12);
  // Camera looking horizontally, floor 1.5 m below (y down): n = (0, -1, 0), d = 1.5.
  const cv::Vec4d floor(0, -1, 0, 1.5);
  const double f = 240, b = 0.12;
  auto disparity_at = [&](double z) { return f * b / z; };        // px
  cv::Mat bg_d(240, 320, CV_32F, cv::Scalar(disparity_at(6.0)));  // wall at 6 m
  PresenceOptions o;
  BackgroundLearner l(o);
  l.add(bg_d);
  const BackgroundModel bg = l.finish();
  // A 0.5 m wide, 1.8 m tall slab at z = 3 m standing on the floor: columns 120..160 at 3 m
  // project 0.5 m; rows from the floor (y = 1.5) up to y = -0.3.
  cv::Mat d = bg_d.clone();
  const int u0 = static_cast<int>(160 - 0.25 * f / 3), u1 = static_cast<int>(160 + 0.25 * f / 3);
  const int v0 = static_cast<int>(120 - 0.3 * f / 3), v1 = static_cast<int>(120 + 1.5 * f / 3);
  d(cv::Rect(u0, v0, u1 - u0, std::min(v1, 240) - v0)).setTo(disparity_at(3.0));
  const cv::Vec3d hazard(0, 0.5, 4.0);
  const ForegroundResult r = find_foreground(d, bg, rig.Q, floor, hazard, o);
  ASSERT_EQ(r.blobs.size(), 1u);
  const ForegroundBlob& blob = r.blobs[0];
  // The slab's floor footprint is 0.5 m x one cell deep; its height above the floor is
  // 1.5 + 0.3 = 1.8 m minus the ignored bottom min_height. Volume ~ 0.5 * 0.1 * 1.8.
  constexpr double kVolumeTol = 0.03;  // m^3: cell quantisation of the footprint
  EXPECT_NEAR(blob.volume_m3, 0.5 * o.cell_m * 1.8, kVolumeTol);
  EXPECT_NEAR(blob.max_height_m, 1.8, 0.05);
  EXPECT_NEAR(blob.nearest_distance_m, 1.0, 0.05);  // z 3 vs hazard at z 4 (floor distance)
  // An empty frame has no foreground.
  EXPECT_TRUE(find_foreground(bg_d, bg, rig.Q, floor, hazard, o).blobs.empty());
  EXPECT_THROW(find_foreground(cv::Mat(10, 10, CV_32F), bg, rig.Q, floor, hazard, o), Error);
}

// RankedNearest against its reference on random point sets split into random cells, and the
// fewer-than-rank case.
TEST(RankedNearest, MatchesTheReferenceOverCellsMergedInAnyOrder) {
  cv::RNG rng(12);
  for (int trial = 0; trial < 200; ++trial) {
    const int rank = 1 + trial % 6;
    const int n = rng.uniform(1, 60);
    std::vector<FloorPoint> points;
    points.reserve(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) points.push_back({cv::Vec3d(i, 0, 0), rng.uniform(0.0, 4.0)});
    std::vector<RankedNearest> cells(4, RankedNearest(rank));
    for (const FloorPoint& p : points) cells[static_cast<std::size_t>(rng.uniform(0, 4))].add(p);
    RankedNearest blob(rank);
    for (const RankedNearest& c : cells) blob.merge(c);
    const std::optional<FloorPoint> got = blob.ranked(),
                                    want = ranked_nearest_reference(points, rank);
    ASSERT_TRUE(got && want);
    EXPECT_EQ(blob.count(), n);
    EXPECT_EQ(got->distance_m, want->distance_m) << "trial " << trial;
    EXPECT_EQ(got->p_left, want->p_left) << "trial " << trial;
  }
  RankedNearest few(3);
  EXPECT_FALSE(few.ranked());
  few.add({cv::Vec3d(1, 0, 0), 2.0});
  few.add({cv::Vec3d(2, 0, 0), 1.5});
  EXPECT_EQ(few.ranked()->distance_m, 1.5);  // fewer than rank: the nearest (stricter)
  few.add({cv::Vec3d(3, 0, 0), 3.0});
  EXPECT_EQ(few.ranked()->distance_m, 3.0);
  EXPECT_THROW(RankedNearest(0), Error);
}

// What the rank is for (docs/monitor.md, "Sequences"): the blob's distance does not follow one
// or two points measured too near, but a real near part of nearest_rank points (a hand or an arm
// reaching towards the hazard) still decides, at the rank-th of its points.
TEST(RankedNearest, AStrayPointDoesNotDecideButAReachingHandDoes) {
  constexpr double kBody = 2.0;  // the torso's front, metres from the hazard
  std::vector<FloorPoint> body;
  body.reserve(300);
  for (int i = 0; i < 300; ++i) body.push_back({cv::Vec3d(0, 0, i), kBody + 0.001 * (i % 50)});
  for (const int rank : {2, 3, 6}) {
    std::vector<FloorPoint> with_outlier = body;
    with_outlier.push_back({cv::Vec3d(9, 9, 9), 0.9});  // one stray disparity 1.1 m nearer
    EXPECT_EQ(ranked_nearest_reference(with_outlier, rank)->distance_m, kBody) << rank;
    // A hand of `rank` sampling points 0.5 m ahead of the torso, its nearest at 1.50 m.
    std::vector<FloorPoint> with_hand = body;
    for (int i = 0; i < rank; ++i) with_hand.push_back({cv::Vec3d(1, 1, i), 1.50 + 0.01 * i});
    const FloorPoint got = *ranked_nearest_reference(with_hand, rank);
    EXPECT_NEAR(got.distance_m, 1.50 + 0.01 * (rank - 1), 1e-12) << rank;
    EXPECT_LT(got.distance_m, kBody - 0.4) << rank;
  }
  // rank 1 is the plain nearest point: the stray one decides.
  std::vector<FloorPoint> with_outlier = body;
  with_outlier.push_back({cv::Vec3d(9, 9, 9), 0.9});
  EXPECT_EQ(ranked_nearest_reference(with_outlier, 1)->distance_m, 0.9);
}

// The same through find_foreground: a slab 0.98 m from the hazard, one sampling point of it
// measured 0.06 m nearer (a stray disparity in the same floor cell), then an "arm" of three
// sampling points as near.
TEST(Foreground, TheBlobsDistanceIsItsRankedPointNotAStrayOne) {
  const Rig rig = make_rectified_rig({320, 240}, 240, {160, 120}, 0.12);
  const cv::Vec4d floor(0, -1, 0, 1.5);
  const double f = 240, b = 0.12;
  auto disparity_at = [&](double z) { return f * b / z; };  // px
  const cv::Vec3d hazard(0, 0.5, 4.0);
  // Floor distance from the hazard of column u at depth z (the floor is y = 1.5, level).
  auto distance = [&](int u, double z) { return std::hypot((u - 160) * z / f, hazard[2] - z); };
  cv::Mat bg_d(240, 320, CV_32F, cv::Scalar(disparity_at(6.0)));
  PresenceOptions o;             // stride 4
  EXPECT_EQ(o.nearest_rank, 1);  // the default: the nearest point
  o.nearest_rank = 3;
  BackgroundLearner l(o);
  l.add(bg_d);
  const BackgroundModel bg = l.finish();
  constexpr double kSlabZ = 3.02, kNearZ = 3.08;  // both in the floor cells z 3.0..3.1
  cv::Mat slab = bg_d.clone();
  slab(cv::Rect(120, 80, 40, 160)).setTo(disparity_at(kSlabZ));  // columns 120..159
  const double slab_m = distance(156, kSlabZ);                   // its nearest sampling column
  constexpr double kTol = 1e-3;                                  // m
  cv::Mat stray = slab.clone();
  stray.at<float>(160, 156) =
      static_cast<float>(disparity_at(kNearZ));  // a sampling point (multiples of 4)
  const ForegroundResult r1 = find_foreground(stray, bg, rig.Q, floor, hazard, o);
  ASSERT_EQ(r1.blobs.size(), 1u);
  EXPECT_NEAR(r1.blobs[0].nearest_distance_m, slab_m, kTol);
  EXPECT_NEAR(r1.blobs[0].closest_distance_m, distance(156, kNearZ), kTol);
  EXPECT_LT(distance(156, kNearZ), slab_m - 0.05);
  o.nearest_rank = 1;  // the plain nearest point: the stray one
  EXPECT_NEAR(find_foreground(stray, bg, rig.Q, floor, hazard, o).blobs[0].nearest_distance_m,
              distance(156, kNearZ), kTol);
  o.nearest_rank = 3;
  // An arm: three sampling points in a row (columns 148, 152, 156) as near as the stray one.
  cv::Mat arm = slab.clone();
  arm(cv::Rect(148, 160, 9, 1)).setTo(disparity_at(kNearZ));
  const ForegroundResult r2 = find_foreground(arm, bg, rig.Q, floor, hazard, o);
  ASSERT_EQ(r2.blobs.size(), 1u);
  EXPECT_NEAR(r2.blobs[0].nearest_distance_m, distance(148, kNearZ), kTol);  // its 3rd nearest
  EXPECT_LT(r2.blobs[0].nearest_distance_m, slab_m - 0.04);
  EXPECT_NEAR(r2.blobs[0].closest_distance_m, distance(156, kNearZ), kTol);
}

TEST(PresenceDisparity, MeasuredOnlyMakesTheInterpolatedPixelsUnknown) {
  cv::Mat d(3, 4, CV_32F, cv::Scalar(12));
  cv::Mat valid(3, 4, CV_8U, cv::Scalar(255));
  valid.at<uchar>(1, 2) = 0;  // filled by the interpolation
  PresenceOptions o;
  const cv::Mat plain = presence_disparity(d, valid, o);
  EXPECT_EQ(plain.data, d.data) << "off: the disparity itself, no copy";
  o.measured_only = true;
  const cv::Mat m = presence_disparity(d, valid, o);
  EXPECT_NE(m.data, d.data) << "the pipeline's buffer is not written";
  EXPECT_EQ(m.at<float>(1, 2), kInf);
  EXPECT_EQ(m.at<float>(1, 1), 12.f);
  EXPECT_EQ(d.at<float>(1, 2), 12.f);
  EXPECT_EQ(cv::countNonZero(m == static_cast<double>(kInf)), 1);
  // No mask (a pipeline without one): the disparity as it is.
  EXPECT_EQ(presence_disparity(d, cv::Mat(), o).data, d.data);
  EXPECT_THROW(presence_disparity(d, cv::Mat(3, 5, CV_8U, cv::Scalar(1)), o), Error);
  EXPECT_THROW(presence_disparity(d, cv::Mat(3, 4, CV_32F, cv::Scalar(1)), o), Error);
  // Learned from measured pixels, a point measured in one frame of three is unknown (the
  // default min_valid_share 0.5) and one measured in two is known.
  o.stride = 1;
  BackgroundLearner l(o);
  for (int i = 0; i < 3; ++i) {
    cv::Mat v(3, 4, CV_8U, cv::Scalar(255));
    if (i > 0) v.at<uchar>(0, 0) = 0;
    if (i == 0) v.at<uchar>(2, 3) = 0;
    l.add(presence_disparity(d, v, o));
  }
  const BackgroundModel b = l.finish();
  EXPECT_EQ(b.disparity.at<float>(0, 0), kInf);
  EXPECT_EQ(b.disparity.at<float>(2, 3), 12.f);
}

// The mask applied at the sampling points (what the monitor runs) against presence_disparity's
// whole masked map (the plain reference): the same background, the same blobs.
TEST(PresenceDisparity, TheMaskAtTheSamplesIsTheMaskedMap) {
  const Rig rig = make_rectified_rig({320, 240}, 240, {160, 120}, 0.12);
  const cv::Vec4d floor(0, -1, 0, 1.5);
  const cv::Vec3d hazard(0, 0.5, 4.0);
  PresenceOptions o;
  o.measured_only = true;
  o.stride = 2;
  cv::RNG rng(7);
  cv::Mat bg_d(240, 320, CV_32F, cv::Scalar(4.8));  // a wall at 6 m
  BackgroundLearner masked(o), reference(o);
  for (int i = 0; i < 3; ++i) {
    cv::Mat v(240, 320, CV_8U);
    rng.fill(v, cv::RNG::UNIFORM, 0, 2);  // half the pixels interpolated
    v *= 255;
    masked.add(bg_d, v);
    reference.add(presence_disparity(bg_d, v, o));
  }
  const BackgroundModel a = masked.finish(), b = reference.finish();
  ASSERT_EQ(cv::norm(a.disparity != b.disparity, cv::NORM_L1), 0);
  // A slab at 3 m, its upper half interpolated.
  cv::Mat d = bg_d.clone(), v(240, 320, CV_8U, cv::Scalar(255));
  d(cv::Rect(140, 96, 40, 144)).setTo(9.6);
  v(cv::Rect(140, 96, 40, 60)).setTo(0);
  const ForegroundResult fm = find_foreground(d, a, rig.Q, floor, hazard, o, v);
  const ForegroundResult fr =
      find_foreground(presence_disparity(d, v, o), a, rig.Q, floor, hazard, o);
  ASSERT_FALSE(fm.blobs.empty());
  ASSERT_EQ(fm.blobs.size(), fr.blobs.size());
  EXPECT_EQ(fm.foreground_points, fr.foreground_points);
  for (size_t i = 0; i < fm.blobs.size(); ++i) {
    EXPECT_EQ(fm.blobs[i].volume_m3, fr.blobs[i].volume_m3) << i;
    EXPECT_EQ(fm.blobs[i].nearest_distance_m, fr.blobs[i].nearest_distance_m) << i;
    EXPECT_EQ(fm.blobs[i].points, fr.blobs[i].points) << i;
  }
  EXPECT_LT(fm.foreground_points, find_foreground(d, a, rig.Q, floor, hazard, o).foreground_points)
      << "the interpolated half is not read";
  EXPECT_THROW(find_foreground(d, a, rig.Q, floor, hazard, o, cv::Mat(10, 10, CV_8U)), Error);
}

TEST(PresenceOptions, ValidateNamesTheField) {
  PresenceOptions o;
  o.max_height_m = 0.1;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("presence.max_height_m = 0.1"), std::string::npos)
        << e.what();
  }
  PresenceOptions rank;
  rank.nearest_rank = 65;
  try {
    rank.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("presence.nearest_rank = 65"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace headloc
