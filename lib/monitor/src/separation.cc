#include "headloc/monitor/separation.h"

#include <algorithm>
#include <cmath>
#include <ostream>

#include "headloc/core/error.h"
#include "headloc/core/format.h"

namespace headloc {

namespace {

void in_range(double v, double lo, double hi, bool lo_open, const char* field) {
  const bool ok = std::isfinite(v) && (lo_open ? v > lo : v >= lo) && v <= hi;
  require_option(ok, std::string("separation.") + field, fixed(v, 4),
                 std::string(lo_open ? "(" : "[") + fixed(lo, 1) + ", " + fixed(hi, 1) + "]");
}

}  // namespace

void SeparationOptions::validate() const {
  in_range(min_person_speed_mps, 0, 5, false, "min_person_speed_mps");
  in_range(reaction_time_s, 0, 5, true, "reaction_time_s");
  in_range(stopping_time_s, 0, 5, false, "stopping_time_s");
  in_range(stopping_distance_m, 0, 5, false, "stopping_distance_m");
  in_range(robot_max_speed_mps, 0, 10, true, "robot_max_speed_mps");
  in_range(intrusion_m, 0, 2, false, "intrusion_m");
  in_range(sensor_uncertainty_m, 0, 1, false, "sensor_uncertainty_m");
  in_range(robot_uncertainty_m, 0, 1, false, "robot_uncertainty_m");
  in_range(slow_margin_m, 0, 10, false, "slow_margin_m");
  in_range(speed_timeout_s, 0, 10, true, "speed_timeout_s");
}

RobotSpeedWatch::RobotSpeedWatch(SeparationOptions options) : options_(options) {
  options_.validate();
}

void RobotSpeedWatch::update(std::uint16_t speed_mm_s, std::uint16_t heartbeat, double t_s) {
  if (!heartbeat_ || *heartbeat_ != heartbeat) {
    heartbeat_ = heartbeat;
    heartbeat_t_s_ = t_s;
  }
  speed_mps_ = speed_mm_s / 1000.0;
}

RobotSpeedWatch::Speed RobotSpeedWatch::speed(double t_s) const {
  const double v_max = options_.robot_max_speed_mps;
  if (!heartbeat_) return {v_max, false, "no robot speed read yet"};
  const double age = t_s - heartbeat_t_s_;
  if (!(age <= options_.speed_timeout_s))
    return {v_max, false,
            "robot speed stale: heartbeat unchanged for " + fixed(age, 3) + " s (at most " +
                fixed(options_.speed_timeout_s, 3) + ")"};
  if (speed_mps_ > v_max)
    return {v_max, false,
            "robot speed " + fixed(speed_mps_, 3) + " m/s above the maximum " + fixed(v_max, 3)};
  return {speed_mps_, true, ""};
}

SeparationTerms protective_separation(const SeparationOptions& o,
                                      std::optional<double> person_speed_mps,
                                      double robot_speed_mps) {
  SeparationTerms t;
  t.v_h = std::max(o.min_person_speed_mps,
                   person_speed_mps && std::isfinite(*person_speed_mps) ? *person_speed_mps : 0.0);
  // Anything not a speed in [0, v_max] is taken as v_max (the stricter).
  t.v_r = std::isfinite(robot_speed_mps) && robot_speed_mps >= 0
              ? std::min(robot_speed_mps, o.robot_max_speed_mps)
              : o.robot_max_speed_mps;
  t.s_h = t.v_h * (o.reaction_time_s + o.stopping_time_s);
  t.s_r = t.v_r * o.reaction_time_s;
  t.s_s = o.stopping_distance_m * (t.v_r / o.robot_max_speed_mps);
  t.c = o.intrusion_m;
  t.z_d = o.sensor_uncertainty_m;
  t.z_r = o.robot_uncertainty_m;
  t.s_p = t.s_h + t.s_r + t.s_s + t.c + t.z_d + t.z_r;
  return t;
}

SeparationDemand separation_demand(const SeparationOptions& o, const SeparationTerms& t,
                                   double distance_m) {
  // NaN (an unknown distance) is the stricter answer; +inf (nobody) demands nothing.
  if (std::isnan(distance_m) || distance_m < t.s_p) return SeparationDemand::kStop;
  if (distance_m < t.s_p + o.slow_margin_m) return SeparationDemand::kSlow;
  return SeparationDemand::kNone;
}

std::string_view to_string(SeparationDemand demand) {
  switch (demand) {
    case SeparationDemand::kSlow:
      return "SLOW";
    case SeparationDemand::kStop:
      return "STOP";
    case SeparationDemand::kNone:
      break;
  }
  return "none";
}

std::ostream& operator<<(std::ostream& os, const SeparationTerms& t) {
  return os << "S_p " << fixed(t.s_p, 3) << " m = S_h " << fixed(t.s_h, 3) << " + S_r "
            << fixed(t.s_r, 3) << " + S_s " << fixed(t.s_s, 3) << " + C " << fixed(t.c, 3)
            << " + Z_d " << fixed(t.z_d, 3) << " + Z_r " << fixed(t.z_r, 3) << " (v_h "
            << fixed(t.v_h, 3) << " m/s, v_r " << fixed(t.v_r, 3) << " m/s)";
}

}  // namespace headloc
