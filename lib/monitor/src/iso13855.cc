#include "headloc/monitor/iso13855.h"

#include <algorithm>
#include <iomanip>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

Iso13855Result iso13855_minimum_distance(const Iso13855Options& o) {
  Iso13855Result r;
  r.t_s = (o.monitor_response_time_ms + o.machine_stop_time_ms) / 1000.0;
  r.c_mm = o.intrusion_distance_mm;
  r.s_with_2000_mm = 2000.0 * r.t_s + r.c_mm;
  if (r.s_with_2000_mm <= 500.0) {
    r.k_mm_s = 2000.0;
    r.s_mm = std::max(r.s_with_2000_mm, 100.0);  // the standard's floor for K = 2000
  } else {
    r.k_mm_s = 1600.0;
    r.s_mm = std::max(1600.0 * r.t_s + r.c_mm, 500.0);
  }
  return r;
}

std::string describe_iso13855(const MonitorConfig& config) {
  const Iso13855Options& o = config.iso13855;
  const Iso13855Result r = iso13855_minimum_distance(o);
  std::ostringstream os;
  os << std::fixed << std::setprecision(0);
  os << "ISO 13855 minimum distance S = K * T + C\n";
  os << "  T = monitor response time " << o.monitor_response_time_ms
     << " ms + machine stopping time " << o.machine_stop_time_ms << " ms = " << std::setprecision(3)
     << r.t_s << " s\n";
  os << std::setprecision(0);
  os << "  C = intrusion distance " << r.c_mm << " mm\n";
  os << "  K = 2000 mm/s: S = 2000 * " << std::setprecision(3) << r.t_s << " + "
     << std::setprecision(0) << r.c_mm << " = " << r.s_with_2000_mm << " mm\n";
  if (r.k_mm_s == 1600.0)
    os << "  S > 500 mm, so K = 1600 mm/s: S = 1600 * " << std::setprecision(3) << r.t_s << " + "
       << std::setprecision(0) << r.c_mm << " = " << r.s_mm << " mm (at least 500 mm)\n";
  os << "  minimum distance S = " << r.s_mm << " mm = " << std::setprecision(3) << r.s_mm / 1000.0
     << " m\n";
  for (const Zone& z : config.zones) {
    if (z.kind != ZoneKind::kStop) continue;
    const double reach_m = zone_reach_m(z);
    const bool ok = reach_m * 1000.0 >= r.s_mm;
    os << "  stop zone '" << z.name << "': " << (z.box ? "nearest box side " : "distance_m ")
       << std::setprecision(3) << reach_m << " m " << (ok ? ">=" : "<") << " S " << r.s_mm / 1000.0
       << " m: "
       << (ok ? "OK"
              : "TOO SMALL (enlarge it or shorten T; the monitor refuses to start unless "
                "allow_short_stop_zone: true)")
       << "\n";
  }
  if (!check_stop_zone(config).stop_zone)
    os << "  no stop zone: the monitor never commands STOP for a person and refuses to start\n";
  os << "headloc is not a certified safety device; see docs/safety.md.\n";
  return os.str();
}

StopZoneCheck check_stop_zone(const MonitorConfig& config) {
  StopZoneCheck c;
  c.minimum_m = iso13855_minimum_distance(config.iso13855).s_mm / 1000.0;
  for (const Zone& z : config.zones)
    if (z.kind == ZoneKind::kStop) c.stop_zone = &z;
  std::ostringstream os;
  os << std::fixed << std::setprecision(3);
  if (!c.stop_zone) {
    os << "no stop zone: the monitor would never command STOP for a person; expected a zone "
          "with kind: stop of at least the ISO 13855 minimum distance S = "
       << c.minimum_m << " m (--print-iso13855 shows the derivation)";
    c.message = os.str();
    return c;
  }
  c.reach_m = zone_reach_m(*c.stop_zone);
  c.short_zone = c.reach_m < c.minimum_m;
  if (c.short_zone) {
    os << "stop zone '" << c.stop_zone->name << "' reaches " << c.reach_m << " m from the hazard"
       << (c.stop_zone->box ? " (the nearest side of its box)" : " (distance_m)")
       << ", less than the ISO 13855 minimum distance S = " << c.minimum_m
       << " m (--print-iso13855 shows the derivation): a person walking in is stopped too late; "
          "enlarge the zone or shorten T (iso13855.*), or set allow_short_stop_zone: true to run "
          "with a warning";
    c.message = os.str();
  }
  return c;
}

StopZoneCheck enforce_stop_zone(const MonitorConfig& config) {
  const StopZoneCheck c = check_stop_zone(config);
  if (!c.stop_zone || (c.short_zone && !config.allow_short_stop_zone))
    throw FileError(config.file, c.message);
  return c;
}

}  // namespace headloc
