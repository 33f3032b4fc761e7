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
  require_option(pose_accel_noise > 0 && pose_accel_noise <= 1e5, "tracking.pose_accel_noise",
                 std::to_string(pose_accel_noise), "(0, 100000] deg/s^2");
  require_option(pose_initial_rate_std > 0 && pose_initial_rate_std <= 1e4,
                 "tracking.pose_initial_rate_std", std::to_string(pose_initial_rate_std),
                 "(0, 10000] deg/s");
  require_option(pose_within_deg > 0 && pose_within_deg <= 90, "tracking.pose_within_deg",
                 std::to_string(pose_within_deg), "(0, 90] degrees");
  require_option(pose_min_confidence >= 0 && pose_min_confidence < 1,
                 "tracking.pose_min_confidence", std::to_string(pose_min_confidence), "[0, 1)");
  require_option(pose_max_unmeasured_s > 0 && std::isfinite(pose_max_unmeasured_s),
                 "tracking.pose_max_unmeasured_s", std::to_string(pose_max_unmeasured_s),
                 "a positive number of seconds");
}

cv::Vec3d TrackPose::sigma_deg() const {
  return {std::sqrt(P[0](0, 0)), std::sqrt(P[1](0, 0)), std::sqrt(P[2](0, 0))};
}

double wrap_deg(double a) {
  if (!std::isfinite(a)) return a;
  double r = std::fmod(a, 360.0);  // (-360, 360)
  if (r > 180.0) r -= 360.0;
  if (r <= -180.0) r += 360.0;
  return r;
}

double pose_sigma_from_confidence(double confidence, double within_deg) {
  const double c = std::clamp(confidence, 1e-6, 1.0 - 1e-9);
  // erfinv(c) by Newton's method on erf(x) - c from Winitzki's approximation (a = 0.147); erf is
  // increasing and convex for x > 0, so the iteration converges from either side in a few steps.
  constexpr double kA = 0.147, kPi = 3.14159265358979323846;
  const double ln = std::log(1.0 - c * c);
  const double first = 2.0 / (kPi * kA) + ln / 2.0;
  double x = std::sqrt(std::sqrt(first * first - ln / kA) - first);
  for (int i = 0; i < 6; ++i) {
    const double step = (std::erf(x) - c) / (2.0 / std::sqrt(kPi) * std::exp(-x * x));
    x -= step;
    if (std::abs(step) < 1e-14 * std::max(1.0, x)) break;
  }
  return within_deg / (std::sqrt(2.0) * x);
}

std::ostream& operator<<(std::ostream& os, const Track& t) {
  os << "track " << t.id << " at [" << t.x(0) << ", " << t.x(1) << ", " << t.x(2) << "] v ["
     << t.x(3) << ", " << t.x(4) << ", " << t.x(5) << "] hits " << t.hits << " missed " << t.missed
     << (t.confirmed ? " confirmed" : " tentative");
  if (t.pose) {
    const cv::Vec3d a = t.pose->angles_deg(), s = t.pose->sigma_deg();
    os << " pose [" << a[0] << ", " << a[1] << ", " << a[2] << "] deg sd [" << s[0] << ", " << s[1]
       << ", " << s[2] << "]";
  }
  return os;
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
  Mat6 f = Mat6::Identity();
  f.topRightCorner<3, 3>() = dt * Eigen::Matrix3d::Identity();
  const double q = options_.accel_noise * options_.accel_noise;
  Mat6 q_noise = Mat6::Zero();
  q_noise.topLeftCorner<3, 3>() = q * dt * dt * dt / 3.0 * Eigen::Matrix3d::Identity();
  q_noise.topRightCorner<3, 3>() = q * dt * dt / 2.0 * Eigen::Matrix3d::Identity();
  q_noise.bottomLeftCorner<3, 3>() = q_noise.topRightCorner<3, 3>();
  q_noise.bottomRightCorner<3, 3>() = q * dt * Eigen::Matrix3d::Identity();
  t.x = f * t.x;
  t.P = f * t.P * f.transpose() + q_noise;
}

void KalmanTracker::correct(Track& t, const cv::Vec3d& z_cv) const {
  const Eigen::Vector3d z(z_cv[0], z_cv[1], z_cv[2]);
  const double r = options_.measurement_noise_m * options_.measurement_noise_m;
  // H = [I 0]: S = P_pp + R, K = P H^T S^-1 (s, k below).
  const Eigen::Matrix3d s = t.P.topLeftCorner<3, 3>() + r * Eigen::Matrix3d::Identity();
  const Eigen::Matrix<double, 6, 3> k = t.P.leftCols<3>() * s.inverse();
  t.x += k * (z - t.x.head<3>());
  Mat6 i_kh = Mat6::Identity();
  i_kh.leftCols<3>() -= k;
  // Joseph form keeps P symmetric positive definite.
  t.P = i_kh * t.P * i_kh.transpose() + k * (r * Eigen::Matrix3d::Identity()) * k.transpose();
}

// Each angle's constant-rate filter over dt (the header's F and Q); a pose not measured for
// pose_max_unmeasured_s is dropped (its prediction would say more than is known).
void KalmanTracker::predict_pose(Track& t, double dt, double t_s) const {
  if (!t.pose) return;
  if (t_s - t.pose->last_measured_s > options_.pose_max_unmeasured_s) {
    t.pose.reset();
    return;
  }
  if (dt <= 0) return;
  Eigen::Matrix2d f = Eigen::Matrix2d::Identity();
  f(0, 1) = dt;
  const double q = options_.pose_accel_noise * options_.pose_accel_noise;
  Eigen::Matrix2d q_noise;
  q_noise << q * dt * dt * dt / 3.0, q * dt * dt / 2.0, q * dt * dt / 2.0, q * dt;
  for (int a = 0; a < 3; ++a) {
    Eigen::Vector2d& x = t.pose->x[a];
    x = f * x;
    x(0) = wrap_deg(x(0));
    t.pose->P[a] = f * t.pose->P[a] * f.transpose() + q_noise;
  }
}

// H = [1 0] per angle, R = sigma(confidence)^2, the innovation wrapped.
void KalmanTracker::correct_pose(Track& t, const PoseMeasurement& z, double t_s) const {
  bool used = false;
  for (int a = 0; a < 3; ++a) {
    const double c = z.confidence[a];
    if (!(c >= options_.pose_min_confidence) || !std::isfinite(z.angles_deg[a])) continue;
    const double sigma = pose_sigma_from_confidence(c, options_.pose_within_deg);
    const double r = sigma * sigma;
    Eigen::Vector2d& x = t.pose->x[a];
    Eigen::Matrix2d& cov = t.pose->P[a];
    const double s = cov(0, 0) + r;
    const Eigen::Vector2d k = cov.col(0) / s;
    x += k * wrap_deg(z.angles_deg[a] - x(0));
    x(0) = wrap_deg(x(0));
    Eigen::Matrix2d i_kh = Eigen::Matrix2d::Identity();
    i_kh.col(0) -= k;
    cov = i_kh * cov * i_kh.transpose() + r * k * k.transpose();
    used = true;
  }
  if (!used) return;
  t.pose->last_measured_s = t_s;
  t.pose->measurements++;
}

// A first pose: the measured angles with their sigmas, rates 0 +- pose_initial_rate_std; nullopt
// when no angle is confident enough.
std::optional<TrackPose> KalmanTracker::new_pose(const PoseMeasurement& z, double t_s) const {
  TrackPose p;
  bool any = false;
  const double rate_var = options_.pose_initial_rate_std * options_.pose_initial_rate_std;
  for (int a = 0; a < 3; ++a) {
    const double c = z.confidence[a];
    const bool usable = c >= options_.pose_min_confidence && std::isfinite(z.angles_deg[a]);
    // An angle not measured yet starts at 0 with a flat prior (180 deg sd): it says nothing.
    const double sigma = usable ? pose_sigma_from_confidence(c, options_.pose_within_deg) : 180.0;
    p.x[a] = Eigen::Vector2d(usable ? wrap_deg(z.angles_deg[a]) : 0.0, 0.0);
    p.P[a] = Eigen::Vector2d(sigma * sigma, rate_var).asDiagonal();
    any = any || usable;
  }
  if (!any) return std::nullopt;
  p.last_measured_s = t_s;
  p.measurements = 1;
  return p;
}

TrackerUpdate KalmanTracker::update(double t_s, const std::vector<cv::Vec3d>& measurements) {
  return update(t_s, measurements, {});
}

TrackerUpdate KalmanTracker::update(double t_s, const std::vector<cv::Vec3d>& measurements,
                                    const std::vector<std::optional<PoseMeasurement>>& poses) {
  if (!poses.empty() && poses.size() != measurements.size())
    throw Error("KalmanTracker::update: " + std::to_string(poses.size()) + " poses for " +
                std::to_string(measurements.size()) +
                " measurements (expected one per "
                "measurement, or none)");
  const auto pose_of = [&](std::size_t m) -> const PoseMeasurement* {
    return poses.empty() || !poses[m] ? nullptr : &*poses[m];
  };
  Stopwatch watch;
  TrackerUpdate out;
  const double dt = have_time_ ? std::max(0.0, t_s - last_t_s_) : 0.0;
  have_time_ = true;
  last_t_s_ = t_s;
  for (Track& t : tracks_) {
    predict(t, dt);
    predict_pose(t, dt, t_s);
  }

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
    if (const PoseMeasurement* z = pose_of(m)) {
      if (t.pose)
        correct_pose(t, *z, t_s);
      else
        t.pose = new_pose(*z, t_s);
    }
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
    if (const PoseMeasurement* z = pose_of(m)) t.pose = new_pose(*z, t_s);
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
