#include "coverage_check.h"

#include <ostream>

#include "head_perception.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"

namespace headloc {

CoverageOptions monitor_coverage_options(const MonitorConfig& config) {
  const LocatePipelineOptions pipeline = monitor_pipeline_options(config.heads);
  CoverageOptions o;
  o.max_disparity = pipeline.disparity.max_disparity;
  o.block = pipeline.disparity.block;
  return o;
}

CoverageMap monitor_coverage(const MonitorConfig& config, const Rig& rig, const cv::Vec4d& floor,
                             const BackgroundModel* background) {
  return compute_coverage(rig, floor, config.hazard_left, config.zones, background,
                          monitor_coverage_options(config));
}

namespace {

std::string limit_text(const MonitorConfig& config) {
  return percent(config.coverage.max_uncovered_stop_share, 0);
}

}  // namespace

CoverageCheck enforce_coverage(const MonitorConfig& config, const CoverageMap& map) {
  CoverageCheck check = check_coverage(map, config.zones, config.coverage);
  if (check.passed() || config.coverage.warn_only) return check;
  std::string message;
  for (const std::string& b : check.blind) message += (message.empty() ? "" : "; ") + b;
  message += " (more than coverage.max_uncovered_stop_share = " + limit_text(config) +
             (map.occlusion_checked
                  ? ""
                  : "; the cameras' view only, no background learned yet, so static objects "
                    "may hide more") +
             "). A person there is not seen: mount the cameras so that they see the stop zone, "
             "or move the zones (headloc-monitor --print-coverage --coverage-picture F.png "
             "shows the map); coverage.warn_only: true runs anyway";
  throw FileError(config.file, message);
}

void warn_coverage(const MonitorConfig& config, const CoverageCheck& check, EventLog* events,
                   std::ostream& warn) {
  if (check.passed()) return;
  warn << "WARNING: ==========================================================================\n";
  for (const std::string& b : check.blind)
    warn << "WARNING: " << config.file.string() << ": " << b << " (more than " << limit_text(config)
         << "): a person there is NOT seen.\n";
  warn << "WARNING: running anyway because the config sets coverage.warn_only: true.\n"
       << "WARNING: ==========================================================================\n"
       << std::flush;
  if (!events) return;
  for (size_t i = 0; i < check.blind.size(); ++i)
    events->log(0, "coverage_blind",
                nlohmann::ordered_json{
                    {"message", check.blind[i]},
                    {"max_uncovered_stop_share", config.coverage.max_uncovered_stop_share},
                    {"warn_only", true}});
}

void report_coverage(const MonitorConfig& config, const CoverageMap& map,
                     const std::filesystem::path& picture, EventLog* events, std::ostream& out) {
  out << coverage_report(map, config.zones);
  const CoverageCheck check = check_coverage(map, config.zones, config.coverage);
  if (check.passed()) {
    out << "coverage check: passes (every stop zone at most " << limit_text(config)
        << " not seen at " << fixed(config.coverage.check_height_m, 1) << " m)\n";
  } else {
    for (const std::string& b : check.blind)
      out << "coverage check: " << (config.coverage.warn_only ? "WARNS" : "REFUSES TO START")
          << ": " << b << " (more than " << limit_text(config) << ")\n";
  }
  if (!picture.empty()) {
    save_image(picture, draw_coverage_map(map, config.zones));
    out << "coverage picture: " << picture.string() << "\n";
  }
  if (events) {
    nlohmann::ordered_json zones = nlohmann::ordered_json::array();
    const int h = map.height_index(config.coverage.check_height_m);
    for (const ZoneCoverage& z : check.zones)
      zones.push_back({{"zone", z.name},
                       {"kind", std::string(to_string(z.kind))},
                       {"uncovered_share", round_to(z.uncovered_share(h), 4)}});
    events->log(0, "coverage_map",
                nlohmann::ordered_json{{"height_m", config.coverage.check_height_m},
                                       {"occlusion_checked", map.occlusion_checked},
                                       {"zones", zones},
                                       {"passed", check.passed()}});
  }
}

}  // namespace headloc
