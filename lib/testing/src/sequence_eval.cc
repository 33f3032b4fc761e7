#include "headloc/testing/sequence_eval.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "headloc/core/error.h"
#include "headloc/io/replay.h"

namespace headloc {

namespace fs = std::filesystem;

namespace {

constexpr std::size_t kExamples = 8;

std::optional<long> frame_number(const std::string& s) {
  long v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size() || s.empty() || v < 0) return std::nullopt;
  return v;
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> cells;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
  if (!line.empty() && line.back() == ',') cells.emplace_back();
  return cells;
}

struct TruthRow {
  long frame = 0;
  std::optional<double> distance_m;
  bool fault = false;
};

std::vector<TruthRow> read_truth_rows(const fs::path& csv) {
  std::ifstream in(csv);
  if (!in) throw FileError(csv, "cannot open the sequence's truth");
  std::string line;
  if (!std::getline(in, line)) throw FileError(csv, "empty: expected a header line");
  const std::vector<std::string> header = split_csv(line);
  const auto column = [&](const std::string& name) -> int {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  };
  const int c_frame = column("frame"), c_dist = column("distance_m"), c_fault = column("fault");
  if (c_frame < 0 || c_dist < 0)
    throw FileError(csv, "header '" + line + "' lacks the columns frame and distance_m");
  std::vector<TruthRow> rows;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const std::vector<std::string> cells = split_csv(line);
    const auto where = [&] { return "line " + std::to_string(number) + " ('" + line + "')"; };
    if (cells.size() != header.size())
      throw FileError(csv, where() + ": " + std::to_string(cells.size()) + " columns, expected " +
                               std::to_string(header.size()));
    TruthRow r;
    const auto f = frame_number(cells[static_cast<std::size_t>(c_frame)]);
    if (!f) throw FileError(csv, where() + ": frame is not a frame number");
    r.frame = *f;
    const std::string& d = cells[static_cast<std::size_t>(c_dist)];
    if (!d.empty()) {
      double v = 0;
      const auto [end, ec] = std::from_chars(d.data(), d.data() + d.size(), v);
      if (ec != std::errc() || end != d.data() + d.size() || !(v >= 0))
        throw FileError(csv, where() + ": distance_m '" + d + "' is not a distance >= 0");
      r.distance_m = v;
    }
    if (c_fault >= 0) {
      const std::string& v = cells[static_cast<std::size_t>(c_fault)];
      if (v != "0" && v != "1" && !v.empty())
        throw FileError(csv, where() + ": fault '" + v + "' is not 0 or 1");
      r.fault = v == "1";
    }
    rows.push_back(r);
  }
  return rows;
}

int strict(SafetyState s) { return strictness(s); }

}  // namespace

std::vector<TruthFrame> read_sequence_truth(const fs::path& replay_dir) {
  const std::vector<ReplayEntry> entries = list_replay(replay_dir);
  std::vector<TruthFrame> frames;
  std::map<long, std::size_t> index;
  std::optional<std::int64_t> t0;
  for (std::size_t i = 0; i < entries.size(); ++i) {
    TruthFrame f;
    f.number = *frame_number(entries[i].name);  // list_replay accepts decimal names only
    if (entries[i].t_left_ns && !t0) t0 = entries[i].t_left_ns;
    f.t_s = entries[i].t_left_ns && t0 ? 1e-9 * static_cast<double>(*entries[i].t_left_ns - *t0)
                                       : static_cast<double>(i) / 30.0;
    index[f.number] = frames.size();
    frames.push_back(f);
  }
  const fs::path csv = replay_dir / "truth.csv";
  for (const TruthRow& r : read_truth_rows(csv)) {
    const auto it = index.find(r.frame);
    if (it == index.end())
      throw FileError(csv, "frame " + std::to_string(r.frame) + " is not in the replay");
    TruthFrame& f = frames[it->second];
    if (r.distance_m)
      f.nearest_m = f.nearest_m ? std::min(*f.nearest_m, *r.distance_m) : r.distance_m;
    f.fault = f.fault || r.fault;
  }
  return frames;
}

std::map<long, SafetyState> read_status_states(const fs::path& status_log) {
  std::ifstream in(status_log);
  if (!in) throw FileError(status_log, "cannot open the status log");
  std::map<long, SafetyState> states;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const auto bad = [&](const std::string& why) {
      return FileError(status_log, "line " + std::to_string(number) + ": " + why);
    };
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object()) throw bad("not a JSON object");
    if (!j.contains("frame") || !j["frame"].is_string() || !j.contains("state") ||
        !j["state"].is_string())
      throw bad("lacks the string fields frame and state");
    const auto state = parse_safety_state(j["state"].get<std::string>());
    if (!state) throw bad("state '" + j["state"].get<std::string>() + "' is not a safety state");
    const std::string frame = j["frame"].get<std::string>();
    if (frame.empty()) continue;  // the run_error line
    const auto n = frame_number(frame);
    if (!n) throw bad("frame '" + frame + "' is not a frame number");
    const auto [it, fresh] = states.emplace(*n, *state);
    if (!fresh && strict(*state) < strict(it->second)) it->second = *state;
  }
  return states;
}

SafetyState demanded_state(std::optional<double> distance_m, const std::vector<Zone>& zones) {
  SafetyState s = SafetyState::kClear;
  for (const Zone& z : zones) {
    if (z.box) throw Error("sequence evaluation: zone '" + z.name + "' is a box; only discs");
    if (distance_m && *distance_m <= z.distance_m) s = stricter(s, state_of(z.kind));
  }
  return s;
}

SequenceScore& SequenceScore::operator+=(const SequenceScore& o) {
  frames += o.frames;
  unanswered += o.unanswered;
  less_strict += o.less_strict;
  for (long f : o.less_strict_frames)
    if (less_strict_frames.size() < kExamples) less_strict_frames.push_back(f);
  fault_frames += o.fault_frames;
  fault_frames_missed += o.fault_frames_missed;
  for (const auto& [k, v] : o.person_frames) person_frames[k] += v;
  for (const auto& [k, v] : o.person_frames_missed) person_frames_missed[k] += v;
  for (const auto& [k, v] : o.never_reached) never_reached[k] += v;
  for (const auto& [k, v] : o.time_to_state_s)
    time_to_state_s[k].insert(time_to_state_s[k].end(), v.begin(), v.end());
  false_stops += o.false_stops;
  unneeded_stop_frames += o.unneeded_stop_frames;
  unneeded_slow_frames += o.unneeded_slow_frames;
  false_slows += o.false_slows;
  duration_s += o.duration_s;
  return *this;
}

double poisson_upper_bound(int events, double confidence) {
  require_option(events >= 0, "events", std::to_string(events), ">= 0");
  require_option(confidence > 0 && confidence < 1, "confidence", std::to_string(confidence),
                 "0 < confidence < 1");
  const auto cdf = [&](double lambda) {  // P(X <= events) for X ~ Poisson(lambda)
    double term = std::exp(-lambda), sum = term;
    for (int k = 1; k <= events; ++k) {
      term *= lambda / k;
      sum += term;
    }
    return sum;
  };
  double lo = 0, hi = events + 10.0 * std::sqrt(events + 1.0) + 10.0;
  for (int it = 0; it < 200; ++it) {  // cdf falls with lambda
    const double mid = 0.5 * (lo + hi);
    (cdf(mid) > 1 - confidence ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

SequenceScore score_sequence(const std::vector<TruthFrame>& truth,
                             const std::map<long, SafetyState>& states,
                             const std::vector<Zone>& zones, int allowed_lag_frames) {
  require_option(allowed_lag_frames >= 0 && allowed_lag_frames <= 30, "allowed_lag_frames",
                 std::to_string(allowed_lag_frames), "0..30 frames");
  SequenceScore s;
  const std::size_t n = truth.size();
  std::vector<SafetyState> demanded(n), shown(n);
  for (std::size_t i = 0; i < n; ++i) {
    demanded[i] = truth[i].fault ? SafetyState::kFault : demanded_state(truth[i].nearest_m, zones);
    const auto it = states.find(truth[i].number);
    if (it == states.end()) ++s.unanswered;
    shown[i] = it == states.end() ? SafetyState::kClear : it->second;
  }
  s.frames = static_cast<int>(n);
  if (n > 1) s.duration_s = truth.back().t_s - truth.front().t_s + (truth[1].t_s - truth[0].t_s);
  // The start-up FAULT: the leading frames the monitor shows FAULT without a fault demanded.
  std::size_t startup_frames = 0;
  while (startup_frames < n && shown[startup_frames] == SafetyState::kFault &&
         !truth[startup_frames].fault)
    ++startup_frames;
  // A stop (a slow) is needed on a frame when it, or one within the hold window before it,
  // demands one (at least SLOW).
  std::size_t last_stop_demand = n, last_slow_demand = n;  // the last such frames (n: none yet)
  const auto recent = [&](std::size_t last, std::size_t i) {
    return last < n && truth[i].t_s - truth[last].t_s <= kStopHoldWindowS;
  };
  for (std::size_t i = 0; i < n; ++i) {
    if (commands_stop(demanded[i])) last_stop_demand = i;
    if (strict(demanded[i]) >= strict(SafetyState::kSlow)) last_slow_demand = i;
    if (i >= startup_frames && commands_stop(shown[i]) && !recent(last_stop_demand, i))
      ++s.unneeded_stop_frames;
    if (i >= startup_frames && shown[i] == SafetyState::kSlow && !recent(last_slow_demand, i))
      ++s.unneeded_slow_frames;
    // With the lag, a frame may show the least strict demand among itself and the frames before.
    int need = strict(demanded[i]);
    for (int k = 1; k <= allowed_lag_frames && static_cast<int>(i) - k >= 0; ++k)
      need = std::min(need, strict(demanded[i - static_cast<std::size_t>(k)]));
    if (strict(shown[i]) < need) {
      ++s.less_strict;
      if (s.less_strict_frames.size() < kExamples) s.less_strict_frames.push_back(truth[i].number);
    }
    if (truth[i].fault) {
      ++s.fault_frames;
      if (shown[i] != SafetyState::kFault) ++s.fault_frames_missed;
    } else if (demanded[i] != SafetyState::kClear) {
      ++s.person_frames[demanded[i]];
      if (strict(shown[i]) < strict(demanded[i])) ++s.person_frames_missed[demanded[i]];
    }
    // Entries into a stricter state that the truth did not demand. The start-up FAULT (the leading
    // run of undemanded FAULT frames: the monitor starts there by design) is not counted, but it
    // does not hide what follows it: a STOP straight after it is an entry like one from CLEAR.
    if (i > 0) {
      const bool stop_now = commands_stop(shown[i]) && i >= startup_frames;
      const bool stop_before = commands_stop(shown[i - 1]) && i - 1 >= startup_frames;
      if (stop_now && !stop_before && !commands_stop(demanded[i])) ++s.false_stops;
      // Into SLOW from a less strict state: the step down from a STOP or FAULT through SLOW (the
      // hold) belongs to that STOP or FAULT.
      const bool slow_now = shown[i] == SafetyState::kSlow;
      const bool from_startup = i - 1 < startup_frames;  // straight out of the start-up FAULT
      if (slow_now && (strict(shown[i - 1]) < strict(SafetyState::kSlow) || from_startup) &&
          strict(demanded[i]) < strict(SafetyState::kSlow))
        ++s.false_slows;
    }
  }
  // Time to state: for each level, each rise of the demand to at least that level.
  for (SafetyState level :
       {SafetyState::kWarning, SafetyState::kSlow, SafetyState::kStop, SafetyState::kFault}) {
    for (std::size_t i = 0; i < n; ++i) {
      const bool rises = strict(demanded[i]) >= strict(level) &&
                         (i == 0 || strict(demanded[i - 1]) < strict(level));
      if (!rises) continue;
      std::size_t j = i;
      while (j < n && strict(shown[j]) < strict(level)) ++j;
      if (j < n)
        s.time_to_state_s[level].push_back(truth[j].t_s - truth[i].t_s);
      else
        ++s.never_reached[level];
    }
  }
  return s;
}

}  // namespace headloc
