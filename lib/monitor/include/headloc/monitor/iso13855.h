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

}  // namespace headloc
