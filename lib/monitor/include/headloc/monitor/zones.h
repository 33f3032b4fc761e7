// Zones around a hazard, and the floor-plane distance from the hazard to a person.
//
// A zone is either a disc or a box on the floor:
//  - disc (distance_m): centred on the hazard's floor projection; a person whose floor projection
//    is within distance_m of it is inside;
//  - box (box): an axis-aligned rectangle in the hazard's floor frame (FloorFrame below), given as
//    [x_min, x_max] x [y_min, y_max] metres; a person whose floor projection is inside (edges
//    included) is inside. A box is a column of unlimited height above that rectangle.
// A stricter zone must lie inside every less strict one (stop inside slow inside warning, edges
// may touch, two zones of the same shape are an error), so the state a person demands is the kind
// of the strictest zone that contains them.
//
// Floor distance: with the floor plane n.x + d = 0 (left rectified frame, unit n pointing up),
// project both points onto the plane, p' = p - (n.p + d) n, and take |hazard' - person'|. Heads are
// 1.5-1.9 m above the floor, so the 3D distance would overstate how far the body (and its reach)
// is from a hazard at another height; the floor distance is what ISO 13855 separation distances
// are. The distance reported for a person is always this distance, whatever the zone shapes.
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

// A rectangle on the floor, metres, in the hazard's floor frame (FloorFrame). x_min < x_max,
// y_min < y_max, all finite.
struct FloorBox {
  double x_min_m = 0, x_max_m = 0;
  double y_min_m = 0, y_max_m = 0;
};

struct Zone {
  std::string name;  // unique, non-empty
  ZoneKind kind = ZoneKind::kWarning;
  double distance_m = 0;  // disc radius on the floor, metres, > 0 (0 when box is set)
  std::optional<FloorBox> box = std::nullopt;  // set: the zone is this box instead of a disc
};

// The hazard's floor frame: origin = the hazard's projection onto the floor; x = the left camera's
// x axis (image right) projected onto the floor; y = n x x (for a camera looking ahead and down, y
// points away from the camera); (x, y, n) is right-handed. If the camera's x axis is (nearly)
// perpendicular to the floor, its z axis is projected instead.
class FloorFrame {
 public:
  FloorFrame(const cv::Vec4d& floor, const cv::Vec3d& hazard_left);
  // Floor coordinates (x, y) of p's projection onto the floor, metres.
  cv::Vec2d to_floor(const cv::Vec3d& p_left) const;
  // The floor point with coordinates xy, left rectified frame, metres.
  cv::Vec3d to_left(const cv::Vec2d& xy) const;
  const cv::Vec3d& origin_left() const { return origin_; }
  const cv::Vec3d& x_axis() const { return x_; }
  const cv::Vec3d& y_axis() const { return y_; }
  const cv::Vec3d& normal() const { return n_; }

 private:
  cv::Vec3d origin_, x_, y_, n_;
};

// Distance between the floor projections of a and b (metres). floor = (nx, ny, nz, d), |n| = 1.
double floor_distance(const cv::Vec3d& a_left, const cv::Vec3d& b_left, const cv::Vec4d& floor);

// Height of p above the floor (metres; negative below).
double height_above_floor(const cv::Vec3d& p_left, const cv::Vec4d& floor);

// Throws Error naming the zone and the value: empty list, empty or duplicate names, distance not
// a positive finite number, an empty or degenerate box, both or neither of distance_m and box, two
// zones of the same kind, or a stricter zone not inside a less strict one ("overlaps").
void validate_zones(const std::vector<Zone>& zones);

// True if the floor point xy (FloorFrame coordinates) is inside the zone, the zone grown by
// margin_m (>= 0) on every side.
bool zone_contains(const Zone& zone, const cv::Vec2d& xy, double margin_m = 0);

// The state the zones demand for a person at floor point xy (CLEAR outside all zones), and the
// zone responsible (nullptr when CLEAR): the strictest zone containing xy grown by margin_m.
struct ZoneVerdict {
  SafetyState state = SafetyState::kClear;
  const Zone* zone = nullptr;
};
ZoneVerdict classify_floor_point(const std::vector<Zone>& zones, const cv::Vec2d& xy,
                                 double margin_m = 0);
// The same for a person at floor distance distance_m from the hazard, for disc zones only (box
// zones need the point, not the distance: they never match here).
ZoneVerdict classify_distance(const std::vector<Zone>& zones, double distance_m);

// The smallest floor distance from the hazard to the zone's edge: the radius of a disc; for a box,
// the distance to its nearest side if it holds the hazard, else 0 (it does not surround it).
double zone_reach_m(const Zone& zone);

std::ostream& operator<<(std::ostream& os, const Zone& zone);

}  // namespace headloc
