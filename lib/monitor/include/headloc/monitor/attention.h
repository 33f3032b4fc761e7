// Attention (issue 13 item 4): does a person's head face the hazard? An aid for the operator and
// the PLC, not a safety function (docs/safety.md, "Attention").
//
// The face direction of a tracked head comes from its smoothed yaw and pitch (KalmanTracker's
// TrackPose; PoseEstimator's angles, DESIGN.md's convention) relative to the line of sight: with
// c = -p / |p| (head to camera, p the head centre in the left rectified frame), up the floor
// normal n (pointing up), L = (n x c) / |n x c| (the camera's +x for a person straight ahead) and
// U = c x L,
//   face = cos(pitch) (cos(yaw) c + sin(yaw) L) + sin(pitch) U.
// The attention angle is the angle between face and the line from the head to the hazard point;
// the person faces the hazard when it is under facing_limit_deg. Unknown: no pose, or the smoothed
// yaw or pitch standard deviation above max_sigma_deg (a pose estimated with little confidence, or
// one only predicted for a while), or a person without a head (a foreground volume).
//
// The optional zone rule (stricter_within_m > 0): a person nearer than stricter_within_m (floor
// distance to the hazard less person_margin_m, as the zones measure it) who does not face it (away
// or unknown: doubt resolves to the stricter state) makes that person's demand stricter_steps
// stricter (CLEAR -> WARNING -> SLOW -> STOP, never beyond STOP). It is joined to the zones' demand
// by the stricter of the two, so it can never make the state laxer.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "headloc/monitor/safety_state.h"
#include "headloc/track/kalman_tracker.h"

namespace headloc {

struct AttentionOptions {
  std::filesystem::path pose_model;  // the pose model (headloc-train-pose), required
  double facing_limit_deg = 30.0;    // facing when the attention angle is under this, (0, 180)
  double max_sigma_deg = 20.0;       // unknown above this smoothed yaw/pitch sd, degrees, (0, 180]
  double stricter_within_m = 0.0;    // zone rule: floor distance, metres, [0, 20] (0 = off)
  int stricter_steps = 1;            // zone rule: levels stricter, [1, 3]
  // The estimator's window alignment (PoseEstimatorOptions::align): a second look at the moved
  // window, better by 1-2 deg at about 2.4 times the time per head (docs/pose.md); off: one look.
  bool pose_align = true;
  void validate() const;
};

enum class Attention { kUnknown, kFacing, kAway };
const char* to_string(Attention attention);  // "unknown", "facing", "away"

struct PersonAttention {
  Attention attention = Attention::kUnknown;
  std::optional<double> angle_deg;  // the attention angle, when the pose is known
};

// The face direction (unit, left rectified frame) of a head at p_left with yaw and pitch in
// degrees; up_left is the floor normal (pointing up). nullopt for a head at the camera's centre
// or straight above or below it (no line of sight to measure the yaw from).
std::optional<cv::Vec3d> face_direction_left(const cv::Vec3d& p_left, double yaw_deg,
                                             double pitch_deg, const cv::Vec3d& up_left);

// The attention of a head track (nullptr or no pose: unknown).
PersonAttention judge_attention(const Track* track, const cv::Vec3d& hazard_left,
                                const cv::Vec3d& up_left, const AttentionOptions& options);

// The zone rule's demand for one person (the header's rule): `state` made stricter_steps stricter
// when the rule is on, distance_m < stricter_within_m (or not a number) and the person does not
// face the hazard; else `state`. Never laxer than `state`, never FAULT.
SafetyState attention_demand(SafetyState state, double distance_m, Attention attention,
                             const AttentionOptions& options);

}  // namespace headloc
