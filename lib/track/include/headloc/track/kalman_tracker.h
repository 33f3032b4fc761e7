// Multi-person tracking with a constant-velocity Kalman filter per person
// (depth-verified-tracking-head-pose.txt, III.C and Algorithm 1: position and head pose predicted
// together, each with its rates: the seed's 12-state filter).
//
// State x = [px py pz vx vy vz] (metres, m/s, left rectified frame). Over dt seconds (eq. 1 with
// no control input): x' = F x, F = [I dt*I; 0 I], process noise from white acceleration of
// spectral density q = accel_noise^2 per axis: Q = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I].
// Measurement (eq. 2): z = H x + v, H = [I 0], v ~ N(0, measurement_noise_m^2 I).
//
// Association: the Hungarian method on Euclidean distance between predicted positions and
// measurements, pairs further apart than gate_m are never matched. Unmatched measurements start
// tentative tracks; a track is confirmed after min_hits updates and deleted after max_missed
// frames without a measurement (tentative tracks: after the first miss). Ids count up from 1 and
// are never reused.
//
// Pose (optional, per measurement): yaw, pitch, roll in degrees (DESIGN.md's convention, as
// PoseEstimator gives them) with a confidence per angle c = P(|error| < pose_within_deg). Each
// angle a has its own constant-rate filter, s = [a, da/dt] (deg, deg/s), F = [1 dt; 0 1], white
// angular acceleration of density q_a = pose_accel_noise^2: Q = q_a [dt^3/3 dt^2/2; dt^2/2 dt],
// predicted with the position on every update. A measurement's noise comes from its confidence:
// for a Gaussian error c = erf(w / (sigma sqrt 2)), so sigma = w / (sqrt 2 erfinv(c)), w =
// pose_within_deg (an angle with c < pose_min_confidence is not used: prediction only). The
// innovation z - a is wrapped to (-180, 180] and the angle after the update too, so a yaw going
// through +-180 stays continuous. A track's pose is absent until its first measured pose, then
// predicted through frames without one, and dropped again after pose_max_unmeasured_s without a
// measured pose. The pose never enters association, the position state or its covariance: the
// positions are bit-identical with and without poses (tests/track).
#pragma once

#include <array>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace headloc {

struct TrackerOptions {
  double accel_noise = 2.0;           // white-acceleration std, m/s^2 per sqrt(s), (0, 100]
  double measurement_noise_m = 0.05;  // position measurement std, metres, (0, 10]
  double initial_velocity_std = 1.0;  // velocity std of a new track, m/s, (0, 100]
  double gate_m = 0.6;                // largest measurement-to-prediction distance matched, m, > 0
  int min_hits = 2;                   // updates before a track is confirmed, >= 1
  int max_missed = 5;                 // frames without a measurement before deletion, >= 0
  // Pose filter (see above).
  double pose_accel_noise = 300.0;      // white angular acceleration, deg/s^2 per sqrt(s), (0, 1e5]
  double pose_initial_rate_std = 60.0;  // angular rate std of a new pose, deg/s, (0, 1e4]
  double pose_within_deg = 10.0;        // w of the confidence P(|error| < w), degrees, (0, 90]
  double pose_min_confidence = 0.05;    // an angle below this confidence is not used, [0, 1)
  double pose_max_unmeasured_s = 2.0;   // pose dropped after this long without one, s, > 0
  void validate() const;
};

// A head pose measured with a head (PoseEstimate's angles_deg and confidence).
struct PoseMeasurement {
  cv::Vec3d angles_deg{0, 0, 0};  // yaw, pitch, roll, degrees (DESIGN.md)
  cv::Vec3d confidence{0, 0, 0};  // per angle, P(|error| < pose_within_deg), [0, 1]
};

// A track's smoothed pose: per angle [angle (deg), rate (deg/s)] and its 2 x 2 covariance.
struct TrackPose {
  std::array<Eigen::Vector2d, 3> x{Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(),
                                   Eigen::Vector2d::Zero()};
  std::array<Eigen::Matrix2d, 3> P{Eigen::Matrix2d::Identity(), Eigen::Matrix2d::Identity(),
                                   Eigen::Matrix2d::Identity()};
  double last_measured_s = 0;  // when a pose was last used
  int measurements = 0;        // poses used so far

  cv::Vec3d angles_deg() const { return {x[0](0), x[1](0), x[2](0)}; }
  cv::Vec3d rates_deg_s() const { return {x[0](1), x[1](1), x[2](1)}; }
  cv::Vec3d sigma_deg() const;  // sqrt of each angle's variance
};

// sigma (degrees) of a zero-mean Gaussian error with P(|error| < within_deg) = confidence:
// within_deg / (sqrt 2 erfinv(confidence)); confidence in (0, 1), clamped to [1e-6, 1 - 1e-9].
double pose_sigma_from_confidence(double confidence, double within_deg);
// a wrapped to (-180, 180] degrees.
double wrap_deg(double a);

struct Track {
  std::uint64_t id = 0;
  Eigen::Matrix<double, 6, 1> x = Eigen::Matrix<double, 6, 1>::Zero();  // [p; v]
  Eigen::Matrix<double, 6, 6> P = Eigen::Matrix<double, 6, 6>::Identity();
  int hits = 0;    // measurements assigned so far
  int missed = 0;  // consecutive frames without a measurement
  bool confirmed = false;
  double last_update_s = 0;
  std::optional<TrackPose> pose;  // absent until a pose was measured (and after a long gap)

  cv::Vec3d position() const { return {x(0), x(1), x(2)}; }
  cv::Vec3d velocity() const { return {x(3), x(4), x(5)}; }
  // Position predicted dt seconds ahead.
  cv::Vec3d predicted(double dt_s) const {
    return {x(0) + dt_s * x(3), x(1) + dt_s * x(4), x(2) + dt_s * x(5)};
  }
};
std::ostream& operator<<(std::ostream& os, const Track& track);

struct TrackerUpdate {
  std::vector<int> measurement_track;  // per measurement: index into tracks, -1 = none (not
                                       // possible after update: unmatched ones start tracks)
  std::vector<std::uint64_t> born;     // ids started this frame
  std::vector<std::uint64_t> died;     // ids deleted this frame
  double time_ms = 0;
};

class KalmanTracker {
 public:
  explicit KalmanTracker(TrackerOptions options = {});

  // Predicts every track to t_s (seconds, non-decreasing), associates the measurements (points in
  // metres, left rectified frame), updates, starts and deletes tracks.
  TrackerUpdate update(double t_s, const std::vector<cv::Vec3d>& measurements);
  // The same, with a pose per measurement (poses.size() == measurements.size(); nullopt: that
  // head has no pose). Association and positions are exactly those of update() without poses.
  // Throws Error for a poses vector of another size.
  TrackerUpdate update(double t_s, const std::vector<cv::Vec3d>& measurements,
                       const std::vector<std::optional<PoseMeasurement>>& poses);

  const std::vector<Track>& tracks() const { return tracks_; }
  // True when there is no confirmed track or one of them missed its last measurement: the next
  // detection should search the full frame.
  bool lost() const;
  const TrackerOptions& options() const { return options_; }

 private:
  void predict(Track& track, double dt_s) const;
  void correct(Track& track, const cv::Vec3d& z) const;
  void predict_pose(Track& track, double dt_s, double t_s) const;
  void correct_pose(Track& track, const PoseMeasurement& z, double t_s) const;
  std::optional<TrackPose> new_pose(const PoseMeasurement& z, double t_s) const;

  TrackerOptions options_;
  std::vector<Track> tracks_;
  std::uint64_t next_id_ = 1;
  bool have_time_ = false;
  double last_t_s_ = 0;
};

// Minimum-cost assignment (Hungarian method, O(n^3)) of a rows x cols cost matrix; entries above
// max_cost (or infinite) are forbidden. Returns per row the column assigned or -1.
std::vector<int> solve_assignment(const std::vector<std::vector<double>>& cost, double max_cost);

}  // namespace headloc
