#include "headloc/monitor/zones.h"

#include <cmath>
#include <map>
#include <ostream>
#include <set>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

SafetyState state_of(ZoneKind kind) {
  switch (kind) {
    case ZoneKind::kWarning:
      return SafetyState::kWarning;
    case ZoneKind::kSlow:
      return SafetyState::kSlow;
    case ZoneKind::kStop:
      return SafetyState::kStop;
  }
  return SafetyState::kFault;
}

std::string_view to_string(ZoneKind kind) {
  switch (kind) {
    case ZoneKind::kWarning:
      return "warning";
    case ZoneKind::kSlow:
      return "slow";
    case ZoneKind::kStop:
      return "stop";
  }
  return "unknown";
}

double height_above_floor(const cv::Vec3d& p_left, const cv::Vec4d& floor) {
  return floor[0] * p_left[0] + floor[1] * p_left[1] + floor[2] * p_left[2] + floor[3];
}

double floor_distance(const cv::Vec3d& a_left, const cv::Vec3d& b_left, const cv::Vec4d& floor) {
  const cv::Vec3d n(floor[0], floor[1], floor[2]);
  const cv::Vec3d a = a_left - height_above_floor(a_left, floor) * n;
  const cv::Vec3d b = b_left - height_above_floor(b_left, floor) * n;
  return cv::norm(a - b);
}

void validate_zones(const std::vector<Zone>& zones) {
  if (zones.empty()) throw Error("zones: the list is empty; expected at least one zone");
  std::set<std::string> names;
  std::map<ZoneKind, const Zone*> by_kind;
  for (std::size_t i = 0; i < zones.size(); ++i) {
    const Zone& z = zones[i];
    const std::string where = "zones[" + std::to_string(i) + "]";
    if (z.name.empty()) throw Error(where + ".name is empty; expected a name");
    if (!names.insert(z.name).second)
      throw Error(where + ".name = '" + z.name + "': duplicate zone name");
    if (!std::isfinite(z.distance_m) || z.distance_m <= 0) {
      std::ostringstream os;
      os << where << " '" << z.name << "' distance_m = " << z.distance_m
         << ": expected a positive number of metres";
      throw Error(os.str());
    }
    auto [it, fresh] = by_kind.emplace(z.kind, &z);
    if (!fresh)
      throw Error(where + " '" + z.name + "': a second zone of kind " +
                  std::string(to_string(z.kind)) + " (first: '" + it->second->name +
                  "'); expected one zone per kind");
  }
  // Stricter kinds must be strictly smaller: otherwise a stricter zone would hide a less strict
  // one (or two limits coincide), which is a mistake in the config.
  for (const auto& [kind_a, a] : by_kind)
    for (const auto& [kind_b, b] : by_kind)
      if (strictness(state_of(kind_a)) > strictness(state_of(kind_b)) &&
          a->distance_m >= b->distance_m) {
        std::ostringstream os;
        os << "zones: '" << a->name << "' (" << to_string(kind_a)
           << ", distance_m = " << a->distance_m << ") overlaps '" << b->name << "' ("
           << to_string(kind_b) << ", distance_m = " << b->distance_m << "); expected a "
           << to_string(kind_a) << " zone smaller than every less strict zone";
        throw Error(os.str());
      }
}

ZoneVerdict classify_distance(const std::vector<Zone>& zones, double distance_m) {
  ZoneVerdict verdict;
  for (const Zone& z : zones) {
    // Inside when distance <= radius; a NaN distance (should not happen) counts as inside.
    const bool inside = !(distance_m > z.distance_m);
    if (inside && strictness(state_of(z.kind)) > strictness(verdict.state)) {
      verdict.state = state_of(z.kind);
      verdict.zone = &z;
    }
  }
  return verdict;
}

std::ostream& operator<<(std::ostream& os, const Zone& zone) {
  return os << zone.name << " (" << to_string(zone.kind) << ", " << zone.distance_m << " m)";
}

}  // namespace headloc
