#include "headloc/track/kalman_tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <ostream>

#include <Eigen/Dense>

#include "headloc/core/error.h"
#include "headloc/core/timer.h"

namespace headloc {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

void TrackerOptions::validate() const {
  require_option(accel_noise > 0 && accel_noise <= 100, "tracking.accel_noise",
                 std::to_string(accel_noise), "(0, 100] m/s^2");
  require_option(measurement_noise_m > 0 && measurement_noise_m <= 10,
                 "tracking.measurement_noise_m", std::to_string(measurement_noise_m),
                 "(0, 10] metres");
  require_option(initial_velocity_std > 0 && initial_velocity_std <= 100,
                 "tracking.initial_velocity_std", std::to_string(initial_velocity_std),
                 "(0, 100] m/s");
  require_option(gate_m > 0 && std::isfinite(gate_m), "tracking.gate_m", std::to_string(gate_m),
                 "a positive number of metres");
  require_option(min_hits >= 1, "tracking.min_hits", std::to_string(min_hits), ">= 1");
  require_option(max_missed >= 0, "tracking.max_missed", std::to_string(max_missed), ">= 0");
}

std::ostream& operator<<(std::ostream& os, const Track& t) {
  return os << "track " << t.id << " at [" << t.x(0) << ", " << t.x(1) << ", " << t.x(2) << "] v ["
            << t.x(3) << ", " << t.x(4) << ", " << t.x(5) << "] hits " << t.hits << " missed "
            << t.missed << (t.confirmed ? " confirmed" : " tentative");
}

std::vector<int> solve_assignment(const std::vector<std::vector<double>>& cost, double max_cost) {
  const int rows = static_cast<int>(cost.size());
  if (rows == 0) return {};
  const int cols = static_cast<int>(cost[0].size());
  std::vector<int> result(rows, -1);
  if (cols == 0) return result;
  // Square matrix; forbidden and padding entries cost "big", chosen above any real sum.
  const int n = std::max(rows, cols);
  const double big = (max_cost + 1.0) * (n + 1) * 2.0;
  auto at = [&](int r, int c) {
    if (r >= rows || c >= cols) return big;
    const double v = cost[r][c];
    return (std::isfinite(v) && v <= max_cost) ? v : big;
  };
  // Shortest augmenting paths with potentials (1-based internal indices).
  std::vector<double> u(n + 1, 0), v(n + 1, 0);
  std::vector<int> p(n + 1, 0), way(n + 1, 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(n + 1, std::numeric_limits<double>::infinity());
    std::vector<char> used(n + 1, 0);
    do {
      used[j0] = 1;
      const int i0 = p[j0];
      double delta = std::numeric_limits<double>::infinity();
      int j1 = 0;
      for (int j = 1; j <= n; ++j) {
        if (used[j]) continue;
        const double cur = at(i0 - 1, j - 1) - u[i0] - v[j];
        if (cur < minv[j]) {
          minv[j] = cur;
          way[j] = j0;
        }
        if (minv[j] < delta) {
          delta = minv[j];
          j1 = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (used[j]) {
          u[p[j]] += delta;
          v[j] -= delta;
        } else {
          minv[j] -= delta;
        }
      }
      j0 = j1;
    } while (p[j0] != 0);
    do {
      const int j1 = way[j0];
      p[j0] = p[j1];
      j0 = j1;
    } while (j0 != 0);
  }
  for (int j = 1; j <= n; ++j) {
    const int r = p[j] - 1, c = j - 1;
    if (r < rows && c < cols && at(r, c) < big) result[r] = c;
  }
  return result;
}

KalmanTracker::KalmanTracker(TrackerOptions options) : options_(options) { options_.validate(); }

void KalmanTracker::predict(Track& t, double dt) const {
  if (dt <= 0) return;
  Mat6 F = Mat6::Identity();
  F.topRightCorner<3, 3>() = dt * Eigen::Matrix3d::Identity();
  const double q = options_.accel_noise * options_.accel_noise;
  Mat6 Q = Mat6::Zero();
  Q.topLeftCorner<3, 3>() = q * dt * dt * dt / 3.0 * Eigen::Matrix3d::Identity();
  Q.topRightCorner<3, 3>() = q * dt * dt / 2.0 * Eigen::Matrix3d::Identity();
  Q.bottomLeftCorner<3, 3>() = Q.topRightCorner<3, 3>();
  Q.bottomRightCorner<3, 3>() = q * dt * Eigen::Matrix3d::Identity();
  t.x = F * t.x;
  t.P = F * t.P * F.transpose() + Q;
}

void KalmanTracker::correct(Track& t, const cv::Vec3d& z_cv) const {
  const Eigen::Vector3d z(z_cv[0], z_cv[1], z_cv[2]);
  const double r = options_.measurement_noise_m * options_.measurement_noise_m;
  // H = [I 0]: S = P_pp + R, K = P H^T S^-1.
  const Eigen::Matrix3d S = t.P.topLeftCorner<3, 3>() + r * Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 6, 3> K = t.P.leftCols<3>() * S.inverse();
  t.x += K * (z - t.x.head<3>());
  Mat6 I_KH = Mat6::Identity();
  I_KH.leftCols<3>() -= K;
  // Joseph form keeps P symmetric positive definite.
  t.P = I_KH * t.P * I_KH.transpose() + K * (r * Eigen::Matrix3d::Identity()) * K.transpose();
}

TrackerUpdate KalmanTracker::update(double t_s, const std::vector<cv::Vec3d>& measurements) {
  Stopwatch watch;
  TrackerUpdate out;
  const double dt = have_time_ ? std::max(0.0, t_s - last_t_s_) : 0.0;
  have_time_ = true;
  last_t_s_ = t_s;
  for (Track& t : tracks_) predict(t, dt);

  std::vector<std::vector<double>> cost(measurements.size(), std::vector<double>(tracks_.size()));
  for (std::size_t m = 0; m < measurements.size(); ++m)
    for (std::size_t k = 0; k < tracks_.size(); ++k)
      cost[m][k] = cv::norm(measurements[m] - tracks_[k].position());
  const std::vector<int> match = solve_assignment(cost, options_.gate_m);

  std::vector<char> track_hit(tracks_.size(), 0);
  out.measurement_track.assign(measurements.size(), -1);
  for (std::size_t m = 0; m < measurements.size(); ++m) {
    if (match[m] < 0) continue;
    Track& t = tracks_[match[m]];
    correct(t, measurements[m]);
    t.hits++;
    t.missed = 0;
    t.last_update_s = t_s;
    if (t.hits >= options_.min_hits) t.confirmed = true;
    track_hit[match[m]] = 1;
    out.measurement_track[m] = match[m];
  }
  // Misses and deaths.
  std::vector<Track> kept;
  std::vector<int> new_index(tracks_.size(), -1);
  for (std::size_t k = 0; k < tracks_.size(); ++k) {
    Track& t = tracks_[k];
    if (!track_hit[k]) t.missed++;
    const bool dead = t.confirmed ? t.missed > options_.max_missed : t.missed > 0;
    if (dead) {
      out.died.push_back(t.id);
    } else {
      new_index[k] = static_cast<int>(kept.size());
      kept.push_back(t);
    }
  }
  tracks_ = std::move(kept);
  for (int& idx : out.measurement_track)
    if (idx >= 0) idx = new_index[idx];
  // Births.
  for (std::size_t m = 0; m < measurements.size(); ++m) {
    if (out.measurement_track[m] >= 0) continue;
    Track t;
    t.id = next_id_++;
    t.x.head<3>() = Eigen::Vector3d(measurements[m][0], measurements[m][1], measurements[m][2]);
    t.P = Mat6::Identity();
    t.P.topLeftCorner<3, 3>() *= options_.measurement_noise_m * options_.measurement_noise_m;
    t.P.bottomRightCorner<3, 3>() *= options_.initial_velocity_std * options_.initial_velocity_std;
    t.hits = 1;
    t.confirmed = options_.min_hits <= 1;
    t.last_update_s = t_s;
    out.measurement_track[m] = static_cast<int>(tracks_.size());
    out.born.push_back(t.id);
    tracks_.push_back(t);
  }
  out.time_ms = watch.elapsed_ms();
  return out;
}

bool KalmanTracker::lost() const {
  bool any_confirmed = false;
  for (const Track& t : tracks_) {
    if (!t.confirmed) continue;
    any_confirmed = true;
    if (t.missed > 0) return true;
  }
  return !any_confirmed;
}

}  // namespace headloc
