// Machine volumes: cut-outs for the machine's own moving parts (docs/monitor.md, "Machine
// volumes"; docs/safety.md, "The hole a cut-out opens").
//
// A machine volume is a box in the hazard's floor frame (FloorFrame, zones.h: the same frame and
// conventions as a box zone), [x_min, x_max] x [y_min, y_max] metres on the floor, from height_lo
// to height_hi metres above it. On a frame, a person-sized foreground blob is the machine's, and no
// person, when
//   - every one of its occupied floor cells lies inside the volume's footprint: the cell's square
//     of side cell_m around its point, taken (in a basis of its own) as a disc of half a diagonal,
//     is inside the box: the cell's point is inside the box shrunk by cell_m / sqrt(2);
//   - its highest point is at most height_hi + cell_m, and its lowest at least height_lo - cell_m
//     above the floor (one cell's tolerance).
// Anything else counts as today (a blob partly outside, taller, or reaching below a raised part,
// and every head, wherever it is).
//
// The latch: a volume is SUSPECT when a person (a head, a coasting head track, or a blob that is
// not the machine's) touches or overlaps its footprint within one cell (the box grown by cell_m +
// cell_m / sqrt(2) for a blob's cell point, by cell_m for a head's floor point). While suspect,
// every foreground inside it counts as a person. Every volume starts suspect; only the operator's
// reset (Monitor::request_reset) clears it, on a frame without a fault on which no person touches
// it and no person demands STOP elsewhere.
#pragma once

#include <iosfwd>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/zones.h"

namespace headloc {

struct MachineVolume {
  std::string name;        // unique, non-empty
  FloorBox box;            // footprint in the hazard's floor frame, metres
  double height_lo_m = 0;  // lowest point of the part above the floor, metres, >= 0
  double height_hi_m = 0;  // highest, metres, > height_lo_m, <= 5
};

// Throws Error naming the volume and the value: empty or duplicate names, a degenerate or
// non-finite box or height range, a volume outside every zone (it would change nothing: most
// likely the wrong frame or sign), a footprint larger than the stop zone's area (the strictest
// zone's without a stop zone: a cut-out larger than what it protects), or restart_interlock off
// (the start-up reset is the operator confirming the volumes are clear of people). An empty list
// is valid (no volumes).
void validate_machine_volumes(const std::vector<MachineVolume>& volumes,
                              const std::vector<Zone>& zones, bool restart_interlock);

// The floor area a zone covers, m^2 (pi r^2 for a disc).
double zone_area_m2(const Zone& zone);
// True if the volume's footprint and the zone share floor (edges touching count).
bool volume_overlaps_zone(const MachineVolume& volume, const Zone& zone);

// The tests above, on floor points (FloorFrame coordinates) and heights above the floor:
// whether a blob with these cell points and this height range is the volume's machine part.
bool blob_inside_volume(const MachineVolume& volume, const std::vector<cv::Vec2d>& cells_xy,
                        double min_height_m, double max_height_m, double cell_m);
// Whether a blob with these cell points touches or overlaps the footprint within one cell.
bool blob_touches_volume(const MachineVolume& volume, const std::vector<cv::Vec2d>& cells_xy,
                         double cell_m);
// Whether a head's floor point is within one cell of the footprint.
bool point_touches_volume(const MachineVolume& volume, const cv::Vec2d& xy, double cell_m);

std::ostream& operator<<(std::ostream& os, const MachineVolume& volume);

}  // namespace headloc
