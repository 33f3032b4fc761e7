// Zones around a hazard, and the floor-plane distance from the hazard to a person.
//
// A zone is a disc on the floor centred on the hazard's floor projection: a person whose floor
// projection is within distance_m of it is inside. Zones of stricter kind must be smaller
// (stop < slow < warning), so the state a distance demands is the kind of the smallest zone that
// contains it.
//
// Floor distance: with the floor plane n.x + d = 0 (left rectified frame, unit n pointing up),
// project both points onto the plane, p' = p - (n.p + d) n, and take |hazard' - person'|. Heads are
// 1.5-1.9 m above the floor, so the 3D distance would overstate how far the body (and its reach)
// is from a hazard at another height; the floor distance is what ISO 13855 separation distances
// are.
#pragma once

#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/safety_state.h"

namespace headloc {

enum class ZoneKind { kWarning, kSlow, kStop };
SafetyState state_of(ZoneKind kind);
std::string_view to_string(ZoneKind kind);

struct Zone {
  std::string name;  // unique, non-empty
  ZoneKind kind = ZoneKind::kWarning;
  double distance_m = 0;  // radius on the floor, metres, > 0
};

// Distance between the floor projections of a and b (metres). floor = (nx, ny, nz, d), |n| = 1.
double floor_distance(const cv::Vec3d& a_left, const cv::Vec3d& b_left, const cv::Vec4d& floor);

// Height of p above the floor (metres; negative below).
double height_above_floor(const cv::Vec3d& p_left, const cv::Vec4d& floor);

// Throws Error naming the zone and the value: empty list, empty or duplicate names, distance not
// a positive finite number, two zones of the same kind, or a stricter zone not strictly smaller
// than a less strict one (overlapping limits).
void validate_zones(const std::vector<Zone>& zones);

// The state the zones demand for a person at floor distance distance_m (CLEAR outside all zones),
// and the zone responsible (nullptr when CLEAR).
struct ZoneVerdict {
  SafetyState state = SafetyState::kClear;
  const Zone* zone = nullptr;
};
ZoneVerdict classify_distance(const std::vector<Zone>& zones, double distance_m);

std::ostream& operator<<(std::ostream& os, const Zone& zone);

}  // namespace headloc
