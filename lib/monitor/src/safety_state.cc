#include "headloc/monitor/safety_state.h"

#include <array>
#include <ostream>

namespace headloc {

namespace {
constexpr std::array<std::string_view, 5> kStateNames = {"CLEAR", "WARNING", "SLOW", "STOP",
                                                         "FAULT"};
}

std::string_view to_string(SafetyState state) {
  return kStateNames.at(static_cast<std::size_t>(state));
}

std::optional<SafetyState> parse_safety_state(std::string_view name) {
  for (std::size_t i = 0; i < kStateNames.size(); ++i)
    if (kStateNames[i] == name) return static_cast<SafetyState>(i);
  return std::nullopt;
}

std::ostream& operator<<(std::ostream& os, SafetyState state) { return os << to_string(state); }

std::string_view to_string(FaultCode code) {
  switch (code) {
    case FaultCode::kCameraLost:
      return "camera_lost";
    case FaultCode::kFrameStale:
      return "frame_stale";
    case FaultCode::kSkew:
      return "skew";
    case FaultCode::kLeftBlack:
      return "left_black";
    case FaultCode::kRightBlack:
      return "right_black";
    case FaultCode::kLeftSaturated:
      return "left_saturated";
    case FaultCode::kRightSaturated:
      return "right_saturated";
    case FaultCode::kLeftFrozen:
      return "left_frozen";
    case FaultCode::kRightFrozen:
      return "right_frozen";
    case FaultCode::kDisparityCollapsed:
      return "disparity_collapsed";
    case FaultCode::kProcessingOverrun:
      return "processing_overrun";
    case FaultCode::kWatchdog:
      return "watchdog";
    case FaultCode::kPerceptionError:
      return "perception_error";
    case FaultCode::kBadFrame:
      return "bad_frame";
    case FaultCode::kFrameCorrupt:
      return "frame_corrupt";
    case FaultCode::kRunError:
      return "run_error";
    case FaultCode::kRigMoved:
      return "rig_moved";
    case FaultCode::kBackgroundRelearn:
      return "background_relearn";
    case FaultCode::kLensObstructed:
      return "lens_obstructed";
  }
  return "unknown";
}

std::ostream& operator<<(std::ostream& os, const Fault& fault) {
  return os << to_string(fault.code) << " (" << fault.detail << ")";
}

std::uint32_t fault_bits(const std::vector<Fault>& faults) {
  std::uint32_t bits = 0;
  for (const Fault& f : faults) bits |= static_cast<std::uint32_t>(f.code);
  return bits;
}

}  // namespace headloc
