// Minimum separation distance per ISO 13855 (section 5/6, whole-body approach to an
// electro-sensitive protective device's detection zone):
//
//   S = K * T + C
//
// T = monitor response time + machine stopping time (seconds), C = intrusion distance (mm).
// First with K = 2000 mm/s; if that S exceeds 500 mm, again with K = 1600 mm/s (walking speed),
// and S not below 500 mm. (The standard's C depends on the device's detection capability; 850 mm is
// its value for reaching over/through with an arm and the usual choice for body detection.)
// headloc is not a certified device: this is the arithmetic the standard prescribes, shown so that
// an integrator can check the stop zone against it (docs/safety.md).
#pragma once

#include <string>
#include <vector>

#include "headloc/monitor/config.h"

namespace headloc {

struct Iso13855Result {
  double t_s = 0;             // total response time T, seconds
  double k_mm_s = 0;          // approach speed used, mm/s
  double c_mm = 0;            // intrusion distance, mm
  double s_mm = 0;            // minimum distance S, mm
  double s_with_2000_mm = 0;  // the first step's S with K = 2000
};

Iso13855Result iso13855_minimum_distance(const Iso13855Options& options);

// The derivation as text, and a check of every stop zone against S ("OK" / "TOO SMALL").
std::string describe_iso13855(const MonitorConfig& config);

// The start-up check of the stop zone against S. "Shorter than S" means: for a disc zone,
// distance_m < S; for a box zone, the shortest floor distance from the hazard's floor point to the
// box's edge (zone_reach_m: the nearest of its four sides; 0 for a box that does not hold the
// hazard) < S. So a person walking straight at the hazard from any direction meets the stop zone
// at least S before the hazard.
struct StopZoneCheck {
  const Zone* stop_zone = nullptr;  // the config's stop zone; nullptr when it has none
  double reach_m = 0;               // zone_reach_m of the stop zone
  double minimum_m = 0;             // S in metres
  bool short_zone = false;          // reach_m < minimum_m
  std::string message;  // what is wrong (without the file name): the zone, both distances, the fix
};
StopZoneCheck check_stop_zone(const MonitorConfig& config);

// Throws FileError naming the config when it has no stop zone, or a stop zone shorter than S
// unless allow_short_stop_zone is set. Returns the check (short_zone true only when allowed).
StopZoneCheck enforce_stop_zone(const MonitorConfig& config);

}  // namespace headloc
