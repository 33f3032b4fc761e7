#include "headloc/track/kalman_tracker.h"

#include <gtest/gtest.h>

#include <random>

#include "headloc/core/rig.h"
#include "headloc/track/roi.h"

namespace headloc {
namespace {

constexpr double kDt = 1.0 / 30.0;

TEST(Assignment, HungarianFindsTheMinimumAndRespectsTheGate) {
  // Greedy nearest neighbour would take (0,0) = 1 and then (1,1) = 10; the optimum is 2 + 3.
  const std::vector<std::vector<double>> cost = {{1, 2}, {3, 10}};
  EXPECT_EQ(solve_assignment(cost, 100), (std::vector<int>{1, 0}));
  EXPECT_EQ(solve_assignment(cost, 2.5), (std::vector<int>{0, -1}));  // 3 and 10 gated out
  EXPECT_EQ(solve_assignment({{5}, {1}, {7}}, 100), (std::vector<int>{-1, 0, -1}));
  EXPECT_TRUE(solve_assignment({}, 1).empty());
}

TEST(Assignment, AgreesWithBruteForceOnRandomMatrices) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + trial % 5;
    std::vector<std::vector<double>> c(n, std::vector<double>(n));
    for (auto& row : c)
      for (double& v : row) v = u(rng);
    const auto a = solve_assignment(c, 10);
    double got = 0;
    for (int i = 0; i < n; ++i) got += c[i][a[i]];
    std::vector<int> perm(n);
    for (int i = 0; i < n; ++i) perm[i] = i;
    double best = 1e9;
    do {
      double s = 0;
      for (int i = 0; i < n; ++i) s += c[i][perm[i]];
      best = std::min(best, s);
    } while (std::next_permutation(perm.begin(), perm.end()));
    ASSERT_NEAR(got, best, 1e-12) << "trial " << trial;
  }
}

// Two people walking on crossing-free straight lines with measurement noise: ids stay stable and
// the filter's estimate agrees with the truth within its own covariance (3 sigma per axis).
TEST(KalmanTracker, TwoPeopleKeepTheirIdsAndVelocities) {
  constexpr double kNoise = 0.03;  // m, measurement noise
  constexpr double kSigmas = 3.0;  // consistency bound
  TrackerOptions o;
  o.measurement_noise_m = kNoise;
  KalmanTracker tracker(o);
  std::mt19937 rng(42);
  std::normal_distribution<double> noise(0, kNoise);
  const cv::Vec3d v1(0.8, 0, -0.5), v2(-0.6, 0, 0.3);
  std::uint64_t id1 = 0, id2 = 0;
  for (int i = 0; i < 60; ++i) {
    const double t = i * kDt;
    const cv::Vec3d p1 = cv::Vec3d(-1, 1.5, 4) + t * v1, p2 = cv::Vec3d(1, 1.6, 2.5) + t * v2;
    std::vector<cv::Vec3d> z = {p1 + cv::Vec3d(noise(rng), noise(rng), noise(rng)),
                                p2 + cv::Vec3d(noise(rng), noise(rng), noise(rng))};
    if (i % 2) std::swap(z[0], z[1]);  // measurement order carries no identity
    const TrackerUpdate u = tracker.update(t, z);
    ASSERT_EQ(tracker.tracks().size(), 2u);
    if (i == 0) {
      EXPECT_EQ(u.born.size(), 2u);
      id1 = tracker.tracks()[u.measurement_track[0]].id;
      id2 = tracker.tracks()[u.measurement_track[1]].id;
    } else {
      EXPECT_TRUE(u.born.empty()) << "frame " << i;
      const std::uint64_t a = tracker.tracks()[u.measurement_track[i % 2 ? 1 : 0]].id;
      EXPECT_EQ(a, id1) << "frame " << i;
    }
  }
  for (const Track& t : tracker.tracks()) {
    EXPECT_TRUE(t.confirmed);
    const cv::Vec3d v = t.id == id1 ? v1 : v2;
    const cv::Vec3d p =
        (t.id == id1 ? cv::Vec3d(-1, 1.5, 4) : cv::Vec3d(1, 1.6, 2.5)) + 59 * kDt * v;
    for (int a = 0; a < 3; ++a) {
      EXPECT_LT(std::abs(t.position()[a] - p[a]), kSigmas * std::sqrt(t.P(a, a))) << t;
      EXPECT_LT(std::abs(t.velocity()[a] - v[a]), kSigmas * std::sqrt(t.P(3 + a, 3 + a))) << t;
    }
    // And the filter is useful: position better than 2 measurement sigmas.
    EXPECT_LT(cv::norm(t.position() - p), 2 * kNoise * std::sqrt(3.0)) << t;
  }
  (void)id2;
}

TEST(KalmanTracker, CoastsThroughMissesThenDiesAndIdsAreNotReused) {
  TrackerOptions o;
  o.max_missed = 3;
  KalmanTracker tracker(o);
  double t = 0;
  for (int i = 0; i < 5; ++i, t += kDt) tracker.update(t, {cv::Vec3d(0.1 * i, 1.5, 3)});
  ASSERT_EQ(tracker.tracks().size(), 1u);
  const std::uint64_t id = tracker.tracks()[0].id;
  EXPECT_FALSE(tracker.lost());
  for (int i = 0; i < 3; ++i, t += kDt) {
    const TrackerUpdate u = tracker.update(t, {});
    EXPECT_TRUE(u.died.empty());
    EXPECT_TRUE(tracker.lost());  // missed: the next search is full frame
  }
  // The prediction kept moving at ~3 m/s along x.
  EXPECT_GT(tracker.tracks()[0].position()[0], 0.5);
  const TrackerUpdate u = tracker.update(t, {});
  EXPECT_EQ(u.died, std::vector<std::uint64_t>{id});
  EXPECT_TRUE(tracker.tracks().empty());
  tracker.update(t + kDt, {cv::Vec3d(0, 1.5, 3)});
  EXPECT_GT(tracker.tracks()[0].id, id);
}

TEST(KalmanTracker, AFarMeasurementStartsANewTrackAndATentativeOneDiesAtOnce) {
  KalmanTracker tracker;
  tracker.update(0, {cv::Vec3d(0, 1.5, 3)});
  tracker.update(kDt, {cv::Vec3d(0, 1.5, 3)});
  const TrackerUpdate u = tracker.update(2 * kDt, {cv::Vec3d(0, 1.5, 3), cv::Vec3d(2, 1.5, 3)});
  EXPECT_EQ(u.born.size(), 1u);
  EXPECT_EQ(tracker.tracks().size(), 2u);
  const TrackerUpdate v = tracker.update(3 * kDt, {cv::Vec3d(0, 1.5, 3)});
  EXPECT_EQ(v.died.size(), 1u);  // the tentative one missed
  EXPECT_EQ(tracker.tracks().size(), 1u);
}

TEST(TrackerOptions, ValidateNamesTheField) {
  TrackerOptions o;
  o.gate_m = -1;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("tracking.gate_m = -1"), std::string::npos) << e.what();
  }
}

// What matters in eq. 5: its depth is in millimetres (the seed's 1-4 m range gives 1.40..2.99;
// in metres it would be 0.867, an ROI smaller than the head), and over the working range the ROI
// is never smaller than the head and grows with depth.
TEST(Roi, SizeFactorIsInMillimetresAndNeverSmallerThanTheHead) {
  constexpr double kTol = 1e-4;
  EXPECT_NEAR(roi_size_factor(1.0), 1.3967, kTol);
  EXPECT_NEAR(roi_size_factor(4.0), 2.9867, kTol);
  double previous = 0;
  for (double z = 0.3; z <= 6.0; z += 0.1) {
    EXPECT_GE(roi_size_factor(z), 1.0) << z << " m";
    EXPECT_GT(roi_size_factor(z), previous) << z << " m";
    previous = roi_size_factor(z);
  }
}

TEST(Roi, PredictedRoiIsCentredOnTheProjectionWithTheEq5Size) {
  const Rig rig = make_rectified_rig({640, 480}, 500, {320, 240}, 0.12);
  RoiOptions o;
  const cv::Vec3d p(0.2, -0.1, 2.0);  // projects to (370, 215)
  const cv::Rect r = predict_roi(p, rig.P1, rig.image_size, o);
  const double side = 500 * o.head_size_m / 2.0 * roi_size_factor(2.0);  // 62.5 px * 1.93
  EXPECT_NEAR(r.width, side, 2.0);
  EXPECT_NEAR(r.x + r.width / 2.0, 370, 1.0);
  EXPECT_NEAR(r.y + r.height / 2.0, 215, 1.0);
  EXPECT_TRUE(predict_roi(cv::Vec3d(0, 0, -1), rig.P1, rig.image_size, o).empty());
  EXPECT_TRUE(predict_roi(cv::Vec3d(50, 0, 1), rig.P1, rig.image_size, o).empty());
}

TEST(Roi, SearchPlanIsFullFrameWhenLostOrPeriodicallyElseTheRois) {
  const Rig rig = make_rectified_rig({640, 480}, 500, {320, 240}, 0.12);
  RoiOptions o;
  o.full_search_every = 10;
  KalmanTracker tracker;
  EXPECT_TRUE(plan_search(tracker, kDt, 1, rig.P1, rig.image_size, o).full_frame);  // no track
  tracker.update(0, {cv::Vec3d(0, 0, 3)});
  tracker.update(kDt, {cv::Vec3d(0, 0, 3)});
  const SearchPlan p = plan_search(tracker, kDt, 3, rig.P1, rig.image_size, o);
  ASSERT_FALSE(p.full_frame);
  ASSERT_EQ(p.rois.size(), 1u);
  EXPECT_LT(p.area_share, 0.05);
  EXPECT_TRUE(p.rois[0].contains({320, 240}));
  EXPECT_TRUE(plan_search(tracker, kDt, 10, rig.P1, rig.image_size, o).full_frame);  // periodic
  tracker.update(2 * kDt, {});
  EXPECT_TRUE(plan_search(tracker, kDt, 11, rig.P1, rig.image_size, o).full_frame);  // missed
}

}  // namespace
}  // namespace headloc
