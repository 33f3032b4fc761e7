// monitor_eval: scores monitor runs against rendered sequences (issue 12). Each --run names a
// family, a replay folder (with truth.csv) and the status log the monitor wrote for it; the zones
// come from the monitor config the runs used. Prints a table per family and overall, and with
// --json writes the same figures as JSON.
//
//   monitor_eval --config cell.yml --run walkin:seq/walkin_1:status_1.jsonl [--run ...]
//                [--lag 1] [--json out.json]
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/stats.h"
#include "headloc/monitor/config.h"
#include "headloc/testing/sequence_eval.h"
#include "headloc/testing/sequence_families.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

struct Run {
  std::string family;
  fs::path replay, status;
};

Run parse_run(const std::string& text) {
  const std::size_t a = text.find(':'), b = text.rfind(':');
  if (a == std::string::npos || a == b || a == 0)
    throw OptionError("--run '" + text + "': expected FAMILY:REPLAY_DIR:STATUS_LOG");
  return {text.substr(0, a), text.substr(a + 1, b - a - 1), text.substr(b + 1)};
}

double per_hour(int count, double seconds) { return seconds > 0 ? count * 3600.0 / seconds : 0; }

// A family of sequence_families() marked safe (nobody enters a zone); other names are not.
bool safe_family(const std::string& name) {
  for (const SequenceFamily& f : sequence_families())
    if (f.name == name) return f.safe;
  return false;
}

nlohmann::ordered_json to_json(const SequenceScore& s) {
  nlohmann::ordered_json j;
  j["frames"] = s.frames;
  j["duration_s"] = round_to(s.duration_s, 3);
  j["less_strict_frames"] = s.less_strict;
  j["less_strict_examples"] = s.less_strict_frames;
  j["unanswered_frames"] = s.unanswered;
  j["fault_frames"] = s.fault_frames;
  j["fault_frames_missed"] = s.fault_frames_missed;
  for (const auto& [state, n] : s.person_frames) {
    const std::string k(to_string(state));
    const auto missed = s.person_frames_missed.find(state);
    j["person_frames"][k] = {
        {"in_zone", n}, {"missed", missed == s.person_frames_missed.end() ? 0 : missed->second}};
  }
  for (const auto& [state, t] : s.time_to_state_s) {
    const auto never = s.never_reached.find(state);
    j["time_to_state_s"][std::string(to_string(state))] = {
        {"count", t.size()},
        {"median", round_to(median(t), 3)},
        {"max", round_to(summarize(t).max, 3)},
        {"never_reached", never == s.never_reached.end() ? 0 : never->second}};
  }
  j["false_stops"] = s.false_stops;
  j["false_slows"] = s.false_slows;
  j["unneeded_stop_frames"] = s.unneeded_stop_frames;
  j["unneeded_slow_frames"] = s.unneeded_slow_frames;
  j["false_stops_per_hour"] = round_to(per_hour(s.false_stops, s.duration_s), 2);
  j["false_slows_per_hour"] = round_to(per_hour(s.false_slows, s.duration_s), 2);
  const double hours = s.duration_s / 3600.0;
  j["hours"] = round_to(hours, 4);
  if (hours > 0) {
    j["false_stops_per_hour_upper95"] = round_to(poisson_upper_bound(s.false_stops) / hours, 2);
    j["false_slows_per_hour_upper95"] = round_to(poisson_upper_bound(s.false_slows) / hours, 2);
  }
  return j;
}

std::string time_text(const SequenceScore& s, SafetyState level) {
  const auto it = s.time_to_state_s.find(level);
  const auto never = s.never_reached.find(level);
  std::string t = "-";
  if (it != s.time_to_state_s.end() && !it->second.empty())
    t = fixed(median(it->second), 2) + "/" + fixed(summarize(it->second).max, 2);
  if (never != s.never_reached.end() && never->second > 0)
    t += " (" + std::to_string(never->second) + " never)";
  return t;
}

std::string missed_text(const SequenceScore& s, SafetyState level) {
  const auto in = s.person_frames.find(level);
  if (in == s.person_frames.end()) return "-";
  const auto m = s.person_frames_missed.find(level);
  return std::to_string(m == s.person_frames_missed.end() ? 0 : m->second) + "/" +
         std::to_string(in->second);
}

void print_row(const std::string& name, const SequenceScore& s) {
  std::printf(
      "%-22s %6d %7.1f %6d %9s %9s %9s %9s %12s %12s %12s %12s %4d %4d %6d %6d\n", name.c_str(),
      s.frames, s.duration_s, s.less_strict,
      (std::to_string(s.fault_frames_missed) + "/" + std::to_string(s.fault_frames)).c_str(),
      missed_text(s, SafetyState::kWarning).c_str(), missed_text(s, SafetyState::kSlow).c_str(),
      missed_text(s, SafetyState::kStop).c_str(), time_text(s, SafetyState::kWarning).c_str(),
      time_text(s, SafetyState::kSlow).c_str(), time_text(s, SafetyState::kStop).c_str(),
      time_text(s, SafetyState::kFault).c_str(), s.false_stops, s.false_slows,
      s.unneeded_stop_frames, s.unneeded_slow_frames);
}

// The safe families' rates: events per hour and the 95% upper bound.
void print_rates(const SequenceScore& safe) {
  const double hours = safe.duration_s / 3600.0;
  if (hours <= 0) return;
  std::printf(
      "safe families: %d frames = %.4f h; false stops %d (%.1f/h, < %.1f/h at 95%%), false slows "
      "%d (%.1f/h, < %.1f/h at 95%%); stopped for nothing on %d frames (%.1f%% of the time), "
      "slowed "
      "for nothing on %d (%.1f%%)\n",
      safe.frames, hours, safe.false_stops, safe.false_stops / hours,
      poisson_upper_bound(safe.false_stops) / hours, safe.false_slows, safe.false_slows / hours,
      poisson_upper_bound(safe.false_slows) / hours, safe.unneeded_stop_frames,
      safe.frames > 0 ? 100.0 * safe.unneeded_stop_frames / safe.frames : 0.0,
      safe.unneeded_slow_frames,
      safe.frames > 0 ? 100.0 * safe.unneeded_slow_frames / safe.frames : 0.0);
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string config, json_out;
    std::vector<std::string> runs;
    int lag = 1;
    app::po::options_description desc("options");
    desc.add_options()("help,h", "show this help")(
        "config", app::po::value(&config)->required(),
        "the monitor config the runs used (its disc zones give the demanded states)")(
        "run", app::po::value(&runs)->required()->composing(),
        "FAMILY:REPLAY_DIR:STATUS_LOG, repeatable: a replay folder with truth.csv and the "
        "status log headloc-monitor wrote for it")(
        "lag", app::po::value(&lag)->default_value(1),
        "frames a state may lag the truth (DESIGN.md allows 1)")(
        "json", app::po::value(&json_out), "also write the figures as JSON to this file");
    app::po::variables_map vm;
    if (!app::parse_command_line(argc, argv, desc, vm,
                                 "monitor_eval --config C --run FAMILY:REPLAY:STATUS [--run ...]"))
      return 0;
    const MonitorConfig cfg = read_monitor_config(config);
    std::map<std::string, SequenceScore> families;
    SequenceScore all, safe;
    for (const std::string& text : runs) {
      const Run r = parse_run(text);
      const SequenceScore s = score_sequence(read_sequence_truth(r.replay),
                                             read_status_states(r.status), cfg.zones, lag);
      families[r.family] += s;
      all += s;
      if (safe_family(r.family)) safe += s;
    }
    std::printf("%-22s %6s %7s %6s %9s %9s %9s %9s %12s %12s %12s %12s %4s %4s %6s %6s\n", "family",
                "frames", "s", "laxer", "fault_miss", "warn_miss", "slow_miss", "stop_miss",
                "to_WARN", "to_SLOW", "to_STOP", "to_FAULT", "fstp", "fslw", "unstop", "unslow");
    for (const auto& [name, s] : families) print_row(name, s);
    if (safe.frames > 0) print_row("safe families", safe);
    print_row("all", all);
    std::printf(
        "(to_X: seconds from the demand's rise to the state, median/max; fstp, fslw: false "
        "entries into STOP or FAULT, into SLOW; unstop, unslow: frames in STOP or FAULT, in "
        "SLOW, with no such demand in the second before)\n");
    print_rates(safe);
    if (all.less_strict > 0) {
      std::printf("less strict than the truth demands at frames:");
      for (long f : all.less_strict_frames) std::printf(" %ld", f);
      std::printf("%s\n",
                  all.less_strict > static_cast<int>(all.less_strict_frames.size()) ? " ..." : "");
    }
    if (!json_out.empty()) {
      nlohmann::ordered_json j;
      for (const auto& [name, s] : families) j["families"][name] = to_json(s);
      if (safe.frames > 0) j["safe_families"] = to_json(safe);
      j["all"] = to_json(all);
      std::ofstream out(json_out);
      out << j.dump(2) << "\n";
      if (!out) throw FileError(json_out, "cannot write");
    }
    return all.less_strict == 0 && all.fault_frames_missed == 0 ? 0 : 3;
  } catch (const std::exception& e) {
    std::cerr << "monitor_eval: error: " << e.what() << "\n";
    return 1;
  }
}
