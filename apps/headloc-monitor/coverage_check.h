// What the cameras see of the zones (lib/monitor coverage.h) in headloc-monitor: the map with
// the monitor's engine (its search range and SAD window), the start-up check of the stop zones
// (config `coverage`), the report and picture of --learn-background and --print-coverage.
#pragma once

#include <filesystem>
#include <iosfwd>

#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/coverage.h"
#include "headloc/monitor/event_log.h"
#include "headloc/monitor/foreground.h"

namespace headloc {

// CoverageOptions with the monitor pipeline's max_disparity and block (monitor_pipeline_options).
CoverageOptions monitor_coverage_options(const MonitorConfig& config);

// The map of the config's hazard and zones on floor; background null: the view only.
CoverageMap monitor_coverage(const MonitorConfig& config, const Rig& rig, const cv::Vec4d& floor,
                             const BackgroundModel* background);

// The start-up check: throws FileError naming the config and each blind stop zone (where it is)
// unless coverage.warn_only; returns the check (passed() false only with warn_only).
CoverageCheck enforce_coverage(const MonitorConfig& config, const CoverageMap& map);

// With warn_only and a failed check: a warning block on warn (stderr) and an event
// "coverage_blind" per blind stop zone. Nothing when the check passed.
void warn_coverage(const MonitorConfig& config, const CoverageCheck& check, EventLog* events,
                   std::ostream& warn);

// The report of --learn-background and --print-coverage: the per-zone shares, what the start-up
// check would say, and the picture (when picture is not empty; coverage_picture's PNG), an event
// "coverage_map" with the stop zones' shares.
void report_coverage(const MonitorConfig& config, const CoverageMap& map,
                     const std::filesystem::path& picture, EventLog* events, std::ostream& out);

}  // namespace headloc
