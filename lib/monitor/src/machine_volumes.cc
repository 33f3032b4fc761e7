#include "headloc/monitor/machine_volumes.h"

#include <algorithm>
#include <cmath>
#include <ostream>
#include <set>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

namespace {

constexpr double kPi = 3.14159265358979323846;

// The box grown by margin_m on every side (negative: shrunk) contains xy. NaN counts as inside
// for the touch tests (stricter) and as outside for the inside test: callers pick.
bool in_box(const FloorBox& b, const cv::Vec2d& xy, double margin_m) {
  return xy[0] >= b.x_min_m - margin_m && xy[0] <= b.x_max_m + margin_m &&
         xy[1] >= b.y_min_m - margin_m && xy[1] <= b.y_max_m + margin_m;
}
bool near_box(const FloorBox& b, const cv::Vec2d& xy, double margin_m) {
  return !(xy[0] < b.x_min_m - margin_m || xy[0] > b.x_max_m + margin_m ||
           xy[1] < b.y_min_m - margin_m || xy[1] > b.y_max_m + margin_m);
}

}  // namespace

double zone_area_m2(const Zone& z) {
  if (z.box) return (z.box->x_max_m - z.box->x_min_m) * (z.box->y_max_m - z.box->y_min_m);
  return kPi * z.distance_m * z.distance_m;
}

bool volume_overlaps_zone(const MachineVolume& v, const Zone& z) {
  const FloorBox& b = v.box;
  if (z.box)
    return b.x_min_m <= z.box->x_max_m && z.box->x_min_m <= b.x_max_m &&
           b.y_min_m <= z.box->y_max_m && z.box->y_min_m <= b.y_max_m;
  // The disc is centred on the hazard (the origin): the box's point nearest the origin.
  const double x = std::clamp(0.0, b.x_min_m, b.x_max_m);
  const double y = std::clamp(0.0, b.y_min_m, b.y_max_m);
  return std::hypot(x, y) <= z.distance_m;
}

void validate_machine_volumes(const std::vector<MachineVolume>& volumes,
                              const std::vector<Zone>& zones, bool restart_interlock) {
  if (volumes.empty()) return;
  if (!restart_interlock)
    throw Error(
        "machine_volumes needs restart_interlock: true: every machine volume starts suspect (it "
        "may hide a person) and only the operator's reset clears it; without the interlock there "
        "is no reset to confirm that nobody is inside");
  // The zone whose area bounds a volume's: the stop zone, else the strictest.
  const Zone* bound = nullptr;
  for (const Zone& z : zones)
    if (!bound || strictness(state_of(z.kind)) > strictness(state_of(bound->kind))) bound = &z;
  std::set<std::string> names;
  for (std::size_t i = 0; i < volumes.size(); ++i) {
    const MachineVolume& v = volumes[i];
    const std::string where = "machine_volumes[" + std::to_string(i) + "]";
    if (v.name.empty()) throw Error(where + ".name is empty; expected a name");
    if (!names.insert(v.name).second)
      throw Error(where + ".name = '" + v.name + "': duplicate machine volume name");
    const FloorBox& b = v.box;
    const bool finite = std::isfinite(b.x_min_m) && std::isfinite(b.x_max_m) &&
                        std::isfinite(b.y_min_m) && std::isfinite(b.y_max_m);
    if (!finite || !(b.x_min_m < b.x_max_m) || !(b.y_min_m < b.y_max_m)) {
      std::ostringstream os;
      os << where << " '" << v.name << "' box x [" << b.x_min_m << ", " << b.x_max_m << "] y ["
         << b.y_min_m << ", " << b.y_max_m
         << "] m: expected a non-empty box, x [min, max] and y [min, max] with min < max, metres";
      throw Error(os.str());
    }
    if (!(std::isfinite(v.height_lo_m) && std::isfinite(v.height_hi_m) && v.height_lo_m >= 0 &&
          v.height_lo_m < v.height_hi_m && v.height_hi_m <= 5)) {
      std::ostringstream os;
      os << where << ".height_m = [" << v.height_lo_m << ", " << v.height_hi_m
         << "]: expected [lo, hi] metres above the floor with 0 <= lo < hi <= 5";
      throw Error(os.str());
    }
    const bool overlaps = std::any_of(zones.begin(), zones.end(),
                                      [&](const Zone& z) { return volume_overlaps_zone(v, z); });
    if (!overlaps)
      throw Error(where + " '" + v.name +
                  "' lies outside every zone: it would change nothing (check the frame: x along "
                  "the left camera's image right, y away from the camera, origin at the hazard's "
                  "foot, as box zones)");
    const double area = (b.x_max_m - b.x_min_m) * (b.y_max_m - b.y_min_m);
    if (bound && area > zone_area_m2(*bound)) {
      std::ostringstream os;
      os << where << " '" << v.name << "' covers " << area << " m^2 of floor, more than the "
         << to_string(bound->kind) << " zone '" << bound->name << "' (" << zone_area_m2(*bound)
         << " m^2): a cut-out larger than the zone it sits in; expected the part's swept space "
            "plus a margin";
      throw Error(os.str());
    }
  }
}

bool blob_inside_volume(const MachineVolume& v, const std::vector<cv::Vec2d>& cells_xy,
                        double min_height_m, double max_height_m, double cell_m) {
  if (cells_xy.empty()) return false;
  // NaN heights fail these comparisons: not the machine's.
  if (!(max_height_m <= v.height_hi_m + cell_m) || !(min_height_m >= v.height_lo_m - cell_m))
    return false;
  const double half_diagonal = cell_m * std::sqrt(0.5);
  return std::all_of(cells_xy.begin(), cells_xy.end(),
                     [&](const cv::Vec2d& c) { return in_box(v.box, c, -half_diagonal); });
}

bool blob_touches_volume(const MachineVolume& v, const std::vector<cv::Vec2d>& cells_xy,
                         double cell_m) {
  const double margin = cell_m + cell_m * std::sqrt(0.5);
  return std::any_of(cells_xy.begin(), cells_xy.end(),
                     [&](const cv::Vec2d& c) { return near_box(v.box, c, margin); });
}

bool point_touches_volume(const MachineVolume& v, const cv::Vec2d& xy, double cell_m) {
  return near_box(v.box, xy, cell_m);
}

std::ostream& operator<<(std::ostream& os, const MachineVolume& v) {
  return os << v.name << " (box x [" << v.box.x_min_m << ", " << v.box.x_max_m << "] y ["
            << v.box.y_min_m << ", " << v.box.y_max_m << "] m, height [" << v.height_lo_m << ", "
            << v.height_hi_m << "] m)";
}

}  // namespace headloc
