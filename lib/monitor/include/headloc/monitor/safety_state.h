// The safety states of a workcell and the faults that force FAULT.
//
// Strictness order: CLEAR < WARNING < SLOW < STOP; FAULT commands the robot exactly as STOP does
// (fail safe) and is the strictest state. Faults are bits so that a PLC can read them as one
// register (docs/monitor.md has the map).
#pragma once

#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace headloc {

enum class SafetyState : std::uint8_t {
  kClear = 0,
  kWarning = 1,
  kSlow = 2,
  kStop = 3,
  kFault = 4
};

// "CLEAR", "WARNING", "SLOW", "STOP", "FAULT".
std::string_view to_string(SafetyState state);
// Parses the names above; nullopt for anything else.
std::optional<SafetyState> parse_safety_state(std::string_view name);
// Larger = stricter. FAULT is strictest.
constexpr int strictness(SafetyState s) { return static_cast<int>(s); }
constexpr SafetyState stricter(SafetyState a, SafetyState b) {
  return strictness(a) >= strictness(b) ? a : b;
}
// True where the robot must be stopped (STOP and FAULT).
constexpr bool commands_stop(SafetyState s) {
  return strictness(s) >= strictness(SafetyState::kStop);
}
std::ostream& operator<<(std::ostream& os, SafetyState state);

// One fault kind per bit of the Modbus fault register.
enum class FaultCode : std::uint32_t {
  kCameraLost = 1u << 0,  // a camera stopped delivering or was unplugged
  kFrameStale = 1u << 1,  // no new frame within the deadline
  kSkew = 1u << 2,        // left/right capture times too far apart
  kLeftBlack = 1u << 3,   // left image (nearly) black: covered or no light
  kRightBlack = 1u << 4,
  kLeftSaturated = 1u << 5,  // left image (nearly) white: blinded
  kRightSaturated = 1u << 6,
  kLeftFrozen = 1u << 7,  // left image identical to the previous ones: stuck driver
  kRightFrozen = 1u << 8,
  kDisparityCollapsed = 1u << 9,  // too few valid disparities to see a person
  kProcessingOverrun = 1u << 10,  // a frame took longer than the response-time budget
  kWatchdog = 1u << 11,           // the pipeline thread stopped reporting
  kPerceptionError = 1u << 12,    // the pipeline threw on a frame
  kBadFrame = 1u << 13,           // a frame of the wrong size or type
  kFrameCorrupt = 1u << 14,       // a frame damaged in transfer or decoding (truncated or corrupt
                                  // JPEG, a buffer the driver flagged, rows repeated at the bottom)
  kRunError = 1u << 15,  // the run ended on an error (an output failed, an exception); exits
  kRigMoved = 1u << 16,  // the rig no longer matches its calibration (a bumped camera; rig_check.h)
  kBackgroundRelearn = 1u << 17,  // the background of the empty cell is being re-learned on command
  kLensObstructed = 1u << 18,     // part of one camera's view is blocked (a lens partly covered;
                                  // lens_check.h)
};

// "camera_lost", "frame_stale", ... (snake case, used in logs and JSON).
std::string_view to_string(FaultCode code);

struct Fault {
  FaultCode code;
  std::string detail;  // human-readable reason with the measured value and the limit
};
std::ostream& operator<<(std::ostream& os, const Fault& fault);

// OR of the fault codes.
std::uint32_t fault_bits(const std::vector<Fault>& faults);

}  // namespace headloc
