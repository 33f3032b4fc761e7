#include "headloc/track/kalman_tracker.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <optional>
#include <random>

#include "headloc/core/error.h"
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

// --- Pose (Algorithm 1: position and pose predicted together) ---

// The confidence of a Gaussian error with this sigma: P(|e| < 10 deg).
double confidence_of(double sigma_deg) { return std::erf(10.0 / (sigma_deg * std::sqrt(2.0))); }

TEST(TrackPose, SigmaFromConfidenceInvertsTheGaussianShare) {
  constexpr double kTol = 1e-6;  // relative
  // (Below about 1.7 deg the confidence is 1 - 1e-9 or more and clamped there: sigma has a floor.)
  for (double sigma : {2.0, 3.0, 10.0, 25.0, 80.0})
    EXPECT_NEAR(pose_sigma_from_confidence(confidence_of(sigma), 10.0), sigma, kTol * sigma)
        << sigma;
  EXPECT_GT(pose_sigma_from_confidence(0.0, 10.0), 1e5);  // no confidence: no information
  EXPECT_NEAR(wrap_deg(190), -170, 1e-12);
  EXPECT_NEAR(wrap_deg(-190), 170, 1e-12);
  EXPECT_EQ(wrap_deg(180), 180);
  EXPECT_EQ(wrap_deg(-180), 180);
  EXPECT_NEAR(wrap_deg(725), 5, 1e-12);
}

// One head turning (yaw 70 sin(2 pi 0.25 t), pitch 20 sin(...)) measured with N(0, 15 deg) noise
// and the matching confidence: after the first second the smoothed angles are much nearer the
// truth than the raw measurements.
TEST(TrackPose, SmoothedYawOfATurningHeadBeatsTheRawMeasurement) {
  constexpr double kSigma = 15.0;   // measurement noise, deg
  constexpr double kBetter = 0.75;  // smoothed RMS error at most this share of the raw
  KalmanTracker tracker;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, kSigma);
  double raw2 = 0, smooth2 = 0, raw_pitch2 = 0, smooth_pitch2 = 0;
  int n = 0;
  for (int i = 0; i < 300; ++i) {
    const double t = i * kDt;
    const double yaw = 70 * std::sin(2 * CV_PI * 0.25 * t),
                 pitch = 20 * std::sin(2 * CV_PI * 0.1 * t);
    PoseMeasurement z;
    z.angles_deg = {yaw + noise(rng), pitch + noise(rng), noise(rng)};
    z.confidence = cv::Vec3d::all(confidence_of(kSigma));
    tracker.update(t, {cv::Vec3d(0, 1.5, 3)}, {z});
    ASSERT_EQ(tracker.tracks().size(), 1u);
    const Track& tr = tracker.tracks()[0];
    ASSERT_TRUE(tr.pose.has_value());
    if (t < 1.0) continue;
    const cv::Vec3d a = tr.pose->angles_deg();
    raw2 += std::pow(z.angles_deg[0] - yaw, 2);
    smooth2 += std::pow(a[0] - yaw, 2);
    raw_pitch2 += std::pow(z.angles_deg[1] - pitch, 2);
    smooth_pitch2 += std::pow(a[1] - pitch, 2);
    ++n;
  }
  const double raw = std::sqrt(raw2 / n), smooth = std::sqrt(smooth2 / n);
  std::cout << "yaw RMS error raw " << raw << " smoothed " << smooth << " deg; pitch raw "
            << std::sqrt(raw_pitch2 / n) << " smoothed " << std::sqrt(smooth_pitch2 / n) << "\n";
  EXPECT_LT(smooth, kBetter * raw);
  EXPECT_LT(std::sqrt(smooth_pitch2 / n), kBetter * std::sqrt(raw_pitch2 / n));
}

// A head turning steadily through +-180 deg (yaw 150 -> -110 at 120 deg/s): the filter follows
// the short way round, never through 0, and its rate stays positive.
TEST(TrackPose, YawWrapsAroundAt180) {
  constexpr double kRate = 120.0;  // deg/s
  constexpr double kTol = 8.0;     // deg, with 2 deg measurement noise
  KalmanTracker tracker;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 2.0);
  for (int i = 0; i < 25; ++i) {
    const double t = i * kDt, yaw = wrap_deg(150 + kRate * t);
    PoseMeasurement z;
    z.angles_deg = {wrap_deg(yaw + noise(rng)), 0, 0};
    z.confidence = cv::Vec3d::all(confidence_of(2.0));
    tracker.update(t, {cv::Vec3d(0, 1.5, 3)}, {z});
    const TrackPose& p = *tracker.tracks()[0].pose;
    EXPECT_LT(std::abs(wrap_deg(p.angles_deg()[0] - yaw)), kTol) << "frame " << i;
    EXPECT_GT(std::abs(p.angles_deg()[0]), 90.0) << "frame " << i;  // never near 0
    EXPECT_LE(std::abs(p.angles_deg()[0]), 180.0);
    if (i > 5) {
      EXPECT_GT(p.rates_deg_s()[0], 0.25 * kRate) << "frame " << i;  // the short way round
    }
  }
}

// Confidence weights the measurements: a confident 0 deg and an unconfident 60 deg, alternating,
// give an estimate near 0; a single measurement moves a settled estimate by more when it is
// confident.
TEST(TrackPose, ConfidenceWeightsTheMeasurements) {
  KalmanTracker tracker;
  for (int i = 0; i < 60; ++i) {
    PoseMeasurement z;
    const bool good = i % 2 == 0;
    z.angles_deg = cv::Vec3d::all(good ? 0.0 : 60.0);
    z.confidence = cv::Vec3d::all(good ? confidence_of(3.0) : confidence_of(40.0));
    tracker.update(i * kDt, {cv::Vec3d(0, 1.5, 3)}, {z});
  }
  const cv::Vec3d a = tracker.tracks()[0].pose->angles_deg();
  for (int k = 0; k < 3; ++k) EXPECT_LT(std::abs(a[k]), 8.0) << a;  // 60 * 3^2/(3^2+40^2) ~ 0.3

  const auto step_after = [](double confidence) {
    KalmanTracker t;
    PoseMeasurement z;
    z.confidence = cv::Vec3d::all(confidence_of(5.0));
    for (int i = 0; i < 30; ++i) t.update(i * kDt, {cv::Vec3d(0, 1.5, 3)}, {z});
    z.angles_deg = {30, 30, 30};
    z.confidence = cv::Vec3d::all(confidence);
    t.update(30 * kDt, {cv::Vec3d(0, 1.5, 3)}, {z});
    return t.tracks()[0].pose->angles_deg()[0];
  };
  EXPECT_GT(step_after(0.9), 2.0 * step_after(0.2));
  // Below pose_min_confidence the angle is not used at all.
  EXPECT_NEAR(step_after(0.01), 0.0, 1e-9);
}

// Without a pose, a track has none; once measured, frames without one only predict it (the
// angle moves by its rate, the sd grows), and after pose_max_unmeasured_s it is dropped.
TEST(TrackPose, NoPoseMeansNoPoseAndAGapOnlyPredicts) {
  TrackerOptions o;
  o.pose_max_unmeasured_s = 0.5;
  KalmanTracker tracker(o);
  tracker.update(0, {cv::Vec3d(0, 1.5, 3)});
  tracker.update(kDt, {cv::Vec3d(0, 1.5, 3)}, {std::nullopt});
  EXPECT_FALSE(tracker.tracks()[0].pose.has_value());
  PoseMeasurement low;
  low.confidence = cv::Vec3d::all(0.01);  // below pose_min_confidence: no pose either
  tracker.update(2 * kDt, {cv::Vec3d(0, 1.5, 3)}, {low});
  EXPECT_FALSE(tracker.tracks()[0].pose.has_value());
  int i = 3;
  for (; i < 33; ++i) {
    PoseMeasurement z;
    z.angles_deg = {60.0 * i * kDt, 0, 0};  // 60 deg/s
    z.confidence = cv::Vec3d::all(confidence_of(2.0));
    tracker.update(i * kDt, {cv::Vec3d(0, 1.5, 3)}, {z});
  }
  const TrackPose before = *tracker.tracks()[0].pose;
  tracker.update(i * kDt, {cv::Vec3d(0, 1.5, 3)}, {std::nullopt});
  const TrackPose& after = *tracker.tracks()[0].pose;
  EXPECT_EQ(after.measurements, before.measurements);
  EXPECT_NEAR(after.angles_deg()[0], before.angles_deg()[0] + kDt * before.rates_deg_s()[0], 1e-9);
  EXPECT_GT(after.sigma_deg()[0], before.sigma_deg()[0]);
  for (++i; i < 60; ++i) tracker.update(i * kDt, {cv::Vec3d(0, 1.5, 3)});
  EXPECT_FALSE(tracker.tracks()[0].pose.has_value()) << tracker.tracks()[0];
  EXPECT_THROW(tracker.update(i * kDt, {cv::Vec3d(0, 1.5, 3)}, {std::nullopt, std::nullopt}),
               Error);
}

// The pose changes neither association nor positions: the same measurements with and without
// poses give bit-identical states, covariances, ids and matches.
TEST(TrackPose, PositionsAreBitIdenticalWithAndWithoutPoses) {
  KalmanTracker plain, posed;
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0, 0.03), angle(0, 40);
  for (int i = 0; i < 80; ++i) {
    const double t = i * kDt;
    std::vector<cv::Vec3d> z = {cv::Vec3d(-1 + 0.02 * i, 1.5, 3) + cv::Vec3d(noise(rng), 0, 0),
                                cv::Vec3d(1 - 0.02 * i, 1.6, 3.2) + cv::Vec3d(0, noise(rng), 0)};
    if (i % 7 == 3) z.pop_back();  // a miss now and then
    std::vector<std::optional<PoseMeasurement>> poses;
    for (std::size_t m = 0; m < z.size(); ++m) {
      PoseMeasurement p;
      p.angles_deg = {angle(rng), angle(rng), angle(rng)};
      p.confidence = cv::Vec3d::all(0.5);
      poses.push_back((i + m) % 3 ? std::optional<PoseMeasurement>(p) : std::nullopt);
    }
    const TrackerUpdate a = plain.update(t, z), b = posed.update(t, z, poses);
    ASSERT_EQ(a.measurement_track, b.measurement_track) << "frame " << i;
    ASSERT_EQ(a.born, b.born);
    ASSERT_EQ(a.died, b.died);
    ASSERT_EQ(plain.tracks().size(), posed.tracks().size());
    for (std::size_t k = 0; k < plain.tracks().size(); ++k) {
      const Track &u = plain.tracks()[k], &v = posed.tracks()[k];
      EXPECT_EQ(u.id, v.id);
      EXPECT_TRUE((u.x.array() == v.x.array()).all()) << "frame " << i;
      EXPECT_TRUE((u.P.array() == v.P.array()).all()) << "frame " << i;
      EXPECT_FALSE(u.pose.has_value());
    }
  }
  EXPECT_TRUE(posed.tracks()[0].pose.has_value());
}

TEST(TrackerOptions, ValidateNamesThePoseFields) {
  TrackerOptions o;
  o.pose_min_confidence = 1.0;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("tracking.pose_min_confidence"), std::string::npos)
        << e.what();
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
