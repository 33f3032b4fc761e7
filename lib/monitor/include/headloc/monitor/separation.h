// Speed and separation monitoring (ISO/TS 15066:2016, clause 5.5.4): the protective separation
// distance that follows the robot's speed, for dynamic zones (issue 15, item 4). This header is
// the formula and the robot-speed input; the config's `separation` section switches it on
// (config.h), the PLC writes the robot's speed and a heartbeat into Modbus holding registers 10
// and 11 (modbus_server.h), and Monitor::assess combines its demand with the fixed zones' by
// taking the stricter (monitor.h; docs/safety.md).
//
//   S_p = S_h + S_r + S_s + C + Z_d + Z_r                                     (ISO/TS 15066 eq. 1)
//   S_h = v_h (T_r + T_s)     the person's approach during the reaction and stopping time
//   S_r = v_r T_r             the robot's travel during the reaction time
//   S_s = s_max (v_r / v_max) the robot's stopping distance: s_max (measured at v_max, ISO 10218-1
//                             annex B) scaled linearly with the speed, which for a constant
//                             deceleration (distance ~ v^2) over-estimates it below v_max
//   C, Z_d, Z_r               intrusion distance, sensor and robot position uncertainty
// with T_s the stopping time at v_max (not scaled: the longer one), v_h the person's speed
// towards the hazard: the tracked speed, but never below min_person_speed_mps (default 1.6 m/s,
// the standard's value when the speed is not measured), and v_r the robot's speed as the PLC
// reports it, or v_max when that report is missing or stale (RobotSpeedWatch).
// A person nearer to the hazard than S_p demands STOP; within slow_margin_m beyond it, SLOW.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>

namespace headloc {

struct SeparationOptions {
  bool enabled = true;                // false: the config keeps the section, the monitor ignores it
  double min_person_speed_mps = 1.6;  // v_h floor, m/s; [0, 5]; 1.6 = untracked value
  double reaction_time_s = 0.25;      // T_r: monitor response + robot controller, s; (0, 5]
  double stopping_time_s = 0.3;       // T_s at the maximum speed, s; [0, 5]
  double stopping_distance_m = 0.25;  // s_max at the maximum speed, m; [0, 5]
  double robot_max_speed_mps = 1.5;   // v_max, m/s; (0, 10]
  double intrusion_m = 0.85;          // C, m; [0, 2]
  double sensor_uncertainty_m = 0.1;  // Z_d, m; [0, 1]
  double robot_uncertainty_m = 0.05;  // Z_r, m; [0, 1]
  double slow_margin_m = 0.5;         // SLOW within S_p + this, m; [0, 10]
  double speed_timeout_s = 0.2;       // the PLC's heartbeat must change within this, s; (0, 10]
  // Throws OptionError naming the field ("separation.reaction_time_s") and the value.
  void validate() const;
};

// The robot's speed from the PLC: a speed register (mm/s) and a heartbeat register that the PLC
// changes at least every speed_timeout_s. Feed every reading (update); speed() is the speed to
// use at time t: v_max when nothing was read yet, when the heartbeat has not changed for
// speed_timeout_s (a stopped PLC program, a lost connection), or when the speed exceeds v_max
// (a wrong register, a wrong unit).
class RobotSpeedWatch {
 public:
  explicit RobotSpeedWatch(SeparationOptions options);
  void update(std::uint16_t speed_mm_s, std::uint16_t heartbeat, double t_s);
  struct Speed {
    double mps = 0;
    bool reported = false;  // false: v_max used
    std::string why;        // why v_max ("" when reported)
  };
  Speed speed(double t_s) const;

 private:
  SeparationOptions options_;
  std::optional<std::uint16_t> heartbeat_;
  double heartbeat_t_s_ = 0;
  double speed_mps_ = 0;
};

struct SeparationTerms {
  double v_h = 0, v_r = 0;  // m/s, as used
  double s_h = 0, s_r = 0, s_s = 0, c = 0, z_d = 0, z_r = 0;
  double s_p = 0;  // their sum, m
};
std::ostream& operator<<(std::ostream& os, const SeparationTerms& t);

// person_speed_mps: the tracked speed towards the hazard (negative: moving away), none when not
// tracked. robot_speed_mps: as RobotSpeedWatch::speed gives it (clamped to [0, v_max]).
SeparationTerms protective_separation(const SeparationOptions& options,
                                      std::optional<double> person_speed_mps,
                                      double robot_speed_mps);

enum class SeparationDemand { kNone, kSlow, kStop };
// STOP nearer than S_p (distance_m < s_p, or NaN), SLOW within slow_margin_m beyond, else none
// (+inf: nobody).
SeparationDemand separation_demand(const SeparationOptions& options, const SeparationTerms& terms,
                                   double distance_m);
std::string_view to_string(SeparationDemand demand);  // "none", "SLOW", "STOP"

// One frame's separation, as the monitor reports it (status log, metrics, MQTT): the terms of the
// person whose distance is nearest to (or deepest inside) their own S_p, or, with nobody seen, of
// an untracked person (v_h = min_person_speed_mps: the S_p a person entering now would face).
struct SeparationStatus {
  SeparationTerms terms;
  RobotSpeedWatch::Speed robot;  // v_r: reported, or v_max and why
  SeparationDemand demand = SeparationDemand::kNone;
  std::optional<double> person_speed_mps;  // that person's tracked speed towards the hazard
  std::optional<double> distance_m;        // that person's floor distance (none: nobody)
  double margin_m = 0;                     // person_margin_m: S_p is compared with distance - this
  std::uint64_t track_id = 0;              // 0: a foreground volume, or nobody
};

}  // namespace headloc
