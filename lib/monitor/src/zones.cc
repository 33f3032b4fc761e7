#include "headloc/monitor/zones.h"

#include <algorithm>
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

FloorFrame::FloorFrame(const cv::Vec4d& floor, const cv::Vec3d& hazard_left)
    : n_(floor[0], floor[1], floor[2]) {
  origin_ = hazard_left - height_above_floor(hazard_left, floor) * n_;
  cv::Vec3d x = cv::Vec3d(1, 0, 0) - n_[0] * n_;
  if (cv::norm(x) < 0.1) x = cv::Vec3d(0, 0, 1) - n_[2] * n_;
  x_ = cv::normalize(x);
  y_ = n_.cross(x_);
}

cv::Vec2d FloorFrame::to_floor(const cv::Vec3d& p_left) const {
  const cv::Vec3d d = p_left - origin_;
  return {d.dot(x_), d.dot(y_)};
}

cv::Vec3d FloorFrame::to_left(const cv::Vec2d& xy) const {
  return origin_ + xy[0] * x_ + xy[1] * y_;
}

namespace {

std::string describe_shape(const Zone& z) {
  std::ostringstream os;
  if (z.box)
    os << "box x [" << z.box->x_min_m << ", " << z.box->x_max_m << "] y [" << z.box->y_min_m << ", "
       << z.box->y_max_m << "] m";
  else
    os << "distance_m = " << z.distance_m;
  return os.str();
}

// a inside b (edges may touch), and not the same shape.
bool inside(const Zone& a, const Zone& b) {
  if (!a.box && !b.box) return a.distance_m < b.distance_m;
  if (!a.box) {  // disc in box
    const FloorBox& q = *b.box;
    return q.x_min_m <= -a.distance_m && q.x_max_m >= a.distance_m && q.y_min_m <= -a.distance_m &&
           q.y_max_m >= a.distance_m;
  }
  const FloorBox& p = *a.box;
  if (!b.box) {  // box in disc: every corner within the radius (the disc is convex)
    for (double x : {p.x_min_m, p.x_max_m})
      for (double y : {p.y_min_m, p.y_max_m})
        if (std::hypot(x, y) > b.distance_m) return false;
    return true;
  }
  const FloorBox& q = *b.box;
  const bool contained = p.x_min_m >= q.x_min_m && p.x_max_m <= q.x_max_m &&
                         p.y_min_m >= q.y_min_m && p.y_max_m <= q.y_max_m;
  const bool same = p.x_min_m == q.x_min_m && p.x_max_m == q.x_max_m && p.y_min_m == q.y_min_m &&
                    p.y_max_m == q.y_max_m;
  return contained && !same;
}

}  // namespace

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
    if (z.box) {
      if (z.distance_m != 0)
        throw Error(where + " '" + z.name +
                    "' has both distance_m and box; expected one of them (a disc or a box)");
      const FloorBox& b = *z.box;
      const bool finite = std::isfinite(b.x_min_m) && std::isfinite(b.x_max_m) &&
                          std::isfinite(b.y_min_m) && std::isfinite(b.y_max_m);
      if (!finite || !(b.x_min_m < b.x_max_m) || !(b.y_min_m < b.y_max_m)) {
        std::ostringstream os;
        os << where << " '" << z.name << "' " << describe_shape(z)
           << ": expected a non-empty box, x [min, max] and y [min, max] with min < max, metres";
        throw Error(os.str());
      }
    } else if (!std::isfinite(z.distance_m) || z.distance_m <= 0) {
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
  // A stricter zone must lie inside every less strict one: otherwise a stricter zone would hide a
  // less strict one (or two limits coincide), which is a mistake in the config.
  for (const auto& [kind_a, a] : by_kind)
    for (const auto& [kind_b, b] : by_kind)
      if (strictness(state_of(kind_a)) > strictness(state_of(kind_b)) && !inside(*a, *b)) {
        std::ostringstream os;
        os << "zones: '" << a->name << "' (" << to_string(kind_a) << ", " << describe_shape(*a)
           << ") overlaps '" << b->name << "' (" << to_string(kind_b) << ", " << describe_shape(*b)
           << "); expected a " << to_string(kind_a)
           << " zone inside (and smaller than) every less strict zone";
        throw Error(os.str());
      }
}

bool zone_contains(const Zone& z, const cv::Vec2d& xy, double margin_m) {
  // NaN coordinates (should not happen) count as inside: the comparisons below are all false.
  if (z.box)
    return !(xy[0] < z.box->x_min_m - margin_m || xy[0] > z.box->x_max_m + margin_m ||
             xy[1] < z.box->y_min_m - margin_m || xy[1] > z.box->y_max_m + margin_m);
  return !(std::hypot(xy[0], xy[1]) > z.distance_m + margin_m);
}

ZoneVerdict classify_floor_point(const std::vector<Zone>& zones, const cv::Vec2d& xy,
                                 double margin_m) {
  ZoneVerdict verdict;
  for (const Zone& z : zones)
    if (strictness(state_of(z.kind)) > strictness(verdict.state) &&
        zone_contains(z, xy, margin_m)) {
      verdict.state = state_of(z.kind);
      verdict.zone = &z;
    }
  return verdict;
}

ZoneVerdict classify_distance(const std::vector<Zone>& zones, double distance_m) {
  ZoneVerdict verdict;
  for (const Zone& z : zones) {
    if (z.box) continue;
    // Inside when distance <= radius; a NaN distance (should not happen) counts as inside.
    const bool in = !(distance_m > z.distance_m);
    if (in && strictness(state_of(z.kind)) > strictness(verdict.state)) {
      verdict.state = state_of(z.kind);
      verdict.zone = &z;
    }
  }
  return verdict;
}

double zone_reach_m(const Zone& z) {
  if (!z.box) return z.distance_m;
  const FloorBox& b = *z.box;
  return std::max(0.0, std::min({-b.x_min_m, b.x_max_m, -b.y_min_m, b.y_max_m}));
}

std::ostream& operator<<(std::ostream& os, const Zone& zone) {
  return os << zone.name << " (" << to_string(zone.kind) << ", " << describe_shape(zone) << ")";
}

}  // namespace headloc
