// Scoring a monitor run against a rendered sequence's ground truth (issue 12: the monitor measured
// as sequences). A sequence is a replay folder with truth.csv; a run is the status log the monitor
// wrote for it (docs/monitor.md). The demanded state of a frame follows from the truth: FAULT on a
// fault frame, else the strictest disc zone holding the nearest person (CLEAR when nobody).
//
// truth.csv (docs/file-formats.md): a header naming the columns, then rows. Used columns:
//   frame       the frame's number ("0007"; matched to the replay and the status log by number)
//   distance_m  the person's true floor distance from the hazard; empty = nobody in this row
//   fault       optional, 1 = a frame on which the monitor must be in FAULT (a black camera, a
//               covered lens, a bumped rig); 0 or missing = no fault
// Several rows for one frame are several people (the nearest counts); a frame without a row has
// nobody and no fault. Other columns (x, y, z, in_image, ...) are ignored.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "headloc/monitor/safety_state.h"
#include "headloc/monitor/zones.h"

namespace headloc {

struct TruthFrame {
  long number = 0;  // frame number
  double t_s = 0;   // capture time from the replay's timestamps (s since its first frame)
  std::optional<double> nearest_m;  // nobody: nullopt
  bool fault = false;
};

// The replay's frames in order with their truth. Throws FileError for a malformed truth.csv (a
// missing column, a value that is not a number, a frame the replay does not have), naming the
// file and the line.
std::vector<TruthFrame> read_sequence_truth(const std::filesystem::path& replay_dir);

// The state the monitor published for each frame number: with several lines for one frame (a
// watchdog line), the least strict one counts (the evaluation takes the monitor's worst moment).
// Lines without a frame (a run_error line) are ignored. Throws FileError for a line that is not the
// documented JSON.
std::map<long, SafetyState> read_status_states(const std::filesystem::path& status_log);

// The state the zones demand for a person at distance d (nullopt = nobody): the strictest disc
// zone with d <= its radius. Throws Error for a box zone (the truth gives distances only).
SafetyState demanded_state(std::optional<double> distance_m, const std::vector<Zone>& zones);

// A stop the truth demanded may be held this long after the demand ends (the monitor's hold
// time and the step down through SLOW) before the frames it stands count as unneeded.
inline constexpr double kStopHoldWindowS = 1.0;

struct SequenceScore {
  int frames = 0;       // truth frames scored
  int unanswered = 0;   // truth frames without a status line (counted as CLEAR: not strict)
  int less_strict = 0;  // frames less strict than the truth demands (after the allowed lag)
  std::vector<long> less_strict_frames;           // the first few, for the report
  int fault_frames = 0, fault_frames_missed = 0;  // fault truth frames; those not in FAULT
  // Per zone kind (the demanded state's kind): person-frames in the zone, and those where the
  // monitor was less strict than the zone (no lag allowed).
  std::map<SafetyState, int> person_frames, person_frames_missed;
  // Per demanded state: seconds from a frame demanding at least that state (after one that did
  // not) to the first frame the monitor was at least as strict.
  std::map<SafetyState, std::vector<double>> time_to_state_s;
  std::map<SafetyState, int> never_reached;  // such rises after which the state never came
  // Entries into STOP or FAULT (from a state that does not stop) / into SLOW (from CLEAR or
  // WARNING) on frames whose truth does not demand them. The start-up FAULT (the leading frames
  // in FAULT without a fault demanded) is not counted, but a STOP or SLOW straight after it is an
  // entry.
  int false_stops = 0, false_slows = 0;
  // Frames (after the start-up FAULT) in STOP or FAULT although neither they nor any frame in the
  // kStopHoldWindowS before them demanded a stop: the time the robot stood for nothing. Entries
  // count events; this counts how long they lasted (one false stop can hold for a whole run).
  int unneeded_stop_frames = 0;
  // Frames in SLOW (after the start-up FAULT) although neither they nor any frame in the
  // kStopHoldWindowS before them demanded at least SLOW.
  int unneeded_slow_frames = 0;
  double duration_s = 0;  // the sequence's length (frames x frame period)

  SequenceScore& operator+=(const SequenceScore& other);
};

// The one-sided upper confidence bound of a Poisson mean after observing `events` (exact: the mean
// at which P(X <= events) = 1 - confidence). 0 events -> -ln(1 - confidence) (2.996 at 95%), so
// "0 false stops in T hours" bounds the rate below 3.0 / T per hour at 95%.
double poisson_upper_bound(int events, double confidence = 0.95);

// Scores one run. allowed_lag_frames: a frame may be as lax as the truth of that many frames
// before it (the state follows the frame it was computed from; DESIGN.md allows one frame).
SequenceScore score_sequence(const std::vector<TruthFrame>& truth,
                             const std::map<long, SafetyState>& states,
                             const std::vector<Zone>& zones, int allowed_lag_frames = 1);

}  // namespace headloc
