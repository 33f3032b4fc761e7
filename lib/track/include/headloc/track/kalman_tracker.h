// Multi-person tracking with a constant-velocity Kalman filter per person
// (depth-verified-tracking-head-pose.txt, III.C; position + velocity, the seed's 12-state filter
// without the pose angles).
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
#pragma once

#include <cstdint>
#include <iosfwd>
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
  void validate() const;
};

struct Track {
  std::uint64_t id = 0;
  Eigen::Matrix<double, 6, 1> x = Eigen::Matrix<double, 6, 1>::Zero();  // [p; v]
  Eigen::Matrix<double, 6, 6> P = Eigen::Matrix<double, 6, 6>::Identity();
  int hits = 0;    // measurements assigned so far
  int missed = 0;  // consecutive frames without a measurement
  bool confirmed = false;
  double last_update_s = 0;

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

  const std::vector<Track>& tracks() const { return tracks_; }
  // True when there is no confirmed track or one of them missed its last measurement: the next
  // detection should search the full frame.
  bool lost() const;
  const TrackerOptions& options() const { return options_; }

 private:
  void predict(Track& track, double dt_s) const;
  void correct(Track& track, const cv::Vec3d& z) const;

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
