#include "headloc/monitor/attention.h"

#include <algorithm>
#include <cmath>

#include "headloc/core/error.h"

namespace headloc {

namespace {
constexpr double kDegPerRad = 180.0 / CV_PI;
}

void AttentionOptions::validate() const {
  require_option(!pose_model.empty(), "attention.pose_model", "none",
                 "a pose model file (headloc-train-pose; models/pose_default.yml.gz)");
  require_option(facing_limit_deg > 0 && facing_limit_deg < 180, "attention.facing_limit_deg",
                 std::to_string(facing_limit_deg), "(0, 180) degrees");
  require_option(max_sigma_deg > 0 && max_sigma_deg <= 180, "attention.max_sigma_deg",
                 std::to_string(max_sigma_deg), "(0, 180] degrees");
  require_option(stricter_within_m >= 0 && stricter_within_m <= 20, "attention.stricter_within_m",
                 std::to_string(stricter_within_m), "[0, 20] metres (0 = the zone rule off)");
  require_option(stricter_steps >= 1 && stricter_steps <= 3, "attention.stricter_steps",
                 std::to_string(stricter_steps), "1, 2 or 3 levels");
}

const char* to_string(Attention a) {
  switch (a) {
    case Attention::kFacing:
      return "facing";
    case Attention::kAway:
      return "away";
    case Attention::kUnknown:
      break;
  }
  return "unknown";
}

std::optional<cv::Vec3d> face_direction_left(const cv::Vec3d& p_left, double yaw_deg,
                                             double pitch_deg, const cv::Vec3d& up_left) {
  const double range = cv::norm(p_left);
  const double up_norm = cv::norm(up_left);
  if (!(range > 1e-9) || !(up_norm > 1e-9)) return std::nullopt;
  const cv::Vec3d c = -p_left / range;  // head to camera
  const cv::Vec3d lateral_raw = (up_left / up_norm).cross(c);
  const double lateral_norm = cv::norm(lateral_raw);
  if (!(lateral_norm > 1e-6)) return std::nullopt;
  const cv::Vec3d l = lateral_raw / lateral_norm;
  const cv::Vec3d u = c.cross(l);
  const double yaw = yaw_deg / kDegPerRad, pitch = pitch_deg / kDegPerRad;
  const cv::Vec3d face =
      std::cos(pitch) * (std::cos(yaw) * c + std::sin(yaw) * l) + std::sin(pitch) * u;
  if (!std::isfinite(face[0]) || !std::isfinite(face[1]) || !std::isfinite(face[2]))
    return std::nullopt;
  return face;
}

PersonAttention judge_attention(const Track* track, const cv::Vec3d& hazard_left,
                                const cv::Vec3d& up_left, const AttentionOptions& options) {
  PersonAttention out;
  if (!track || !track->pose) return out;
  const cv::Vec3d a = track->pose->angles_deg(), s = track->pose->sigma_deg();
  const cv::Vec3d p = track->position();
  const std::optional<cv::Vec3d> face = face_direction_left(p, a[0], a[1], up_left);
  const cv::Vec3d to_hazard = hazard_left - p;
  const double d = cv::norm(to_hazard);
  if (!face || !(d > 1e-9)) return out;
  const double cosine = std::clamp(face->dot(to_hazard) / d, -1.0, 1.0);
  out.angle_deg = std::acos(cosine) * kDegPerRad;
  // Unknown when the smoothed pose says it does not know (NaN sigmas fail the test, too).
  if (!(s[0] <= options.max_sigma_deg) || !(s[1] <= options.max_sigma_deg)) return out;
  out.attention = *out.angle_deg < options.facing_limit_deg ? Attention::kFacing : Attention::kAway;
  return out;
}

SafetyState attention_demand(SafetyState state, double distance_m, Attention attention,
                             const AttentionOptions& options) {
  if (!(options.stricter_within_m > 0)) return state;
  if (attention == Attention::kFacing) return state;
  // An unknown distance (NaN) is no distance at all: the rule applies.
  if (distance_m >= options.stricter_within_m) return state;
  if (strictness(state) >= strictness(SafetyState::kStop)) return state;
  const int level =
      std::min(strictness(state) + options.stricter_steps, strictness(SafetyState::kStop));
  return stricter(state, static_cast<SafetyState>(level));
}

}  // namespace headloc
