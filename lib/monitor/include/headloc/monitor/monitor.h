// The per-frame monitor logic: tracking, presence, zones, faults and the state machine, without
// threads or I/O (run_monitor in runner.h adds those), so tests drive it frame by frame.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "headloc/core/rig.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/faults.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/perception.h"
#include "headloc/monitor/state_machine.h"
#include "headloc/track/kalman_tracker.h"
#include "headloc/track/roi.h"

namespace headloc {

struct PersonStatus {
  std::uint64_t track_id = 0;  // Kalman track id; 0 for a foreground blob without a head
  cv::Vec3d p_left;            // metres, left rectified frame (head centre or nearest blob point)
  double distance_m = 0;       // floor distance to the hazard
  bool from_head = true;       // false: a person-sized foreground volume
  bool coasting = false;       // the track missed this frame; its prediction is used
  std::string zone;            // the zone it is in, empty if none
  cv::Rect box;                // head box, left rectified pixels (empty: coasting or foreground)
  // Foreground only: the blob's occupied floor cells (ForegroundBlob::footprint_left).
  std::vector<cv::Vec3d> footprint_left;
};

struct MonitorStep {
  std::string frame;        // the frame's name
  std::uint64_t index = 0;  // frames stepped so far
  double t_s = 0;           // monitor time of the step
  SafetyState state = SafetyState::kFault;
  SafetyState zone_demand = SafetyState::kClear;
  std::optional<double> nearest_m;  // nearest person's floor distance to the hazard
  std::vector<Fault> faults;
  std::vector<PersonStatus> people;
  std::optional<StateTransition> transition;
  std::vector<std::uint64_t> tracks_born, tracks_died;
  std::optional<bool> reset_accepted;  // a pending reset request was accepted / refused
  double foreground_volume_m3 = 0;
  double perception_ms = 0;  // the pipeline's time for this frame
  double monitor_ms = 0;     // this step's own time
};

class Monitor {
 public:
  // background: the learned empty cell (nullopt: presence without a face is off).
  Monitor(const MonitorConfig& config, const Rig& rig, std::optional<BackgroundModel> background);

  // Where the pipeline should search the next frame (taken at monitor time t_s).
  SearchPlan plan_search(double t_s) const;

  // One processed frame. perception is nullptr if the pipeline threw (perception_error says why).
  // now_ns is the steady clock when judged; t_s the monitor's time (seconds) for the hold timer.
  MonitorStep step(const StereoFrame& frame, const PerceptionResult* perception,
                   const std::string& perception_error, std::int64_t now_ns, double t_s);
  // A step without a frame: the source timed out or was lost (faults say which).
  MonitorStep step_without_frame(const std::vector<Fault>& faults, double t_s,
                                 const std::string& name);

  void request_reset() { machine_.request_reset(); }
  SafetyState state() const { return machine_.state(); }
  const KalmanTracker& tracker() const { return tracker_; }
  const cv::Vec4d& floor_plane() const { return floor_; }
  const FloorFrame& floor_frame() const { return floor_frame_; }
  const Rig& rig() const { return rig_; }
  const MonitorConfig& config() const { return config_; }

 private:
  MonitorStep finish(MonitorStep step, const std::string& reason);

  MonitorConfig config_;
  Rig rig_;
  cv::Vec4d floor_;
  FloorFrame floor_frame_;
  std::optional<BackgroundModel> background_;
  FrameFaultDetector faults_;
  KalmanTracker tracker_;
  SafetyStateMachine machine_;
  std::uint64_t index_ = 0;
  double last_tracker_t_s_ = 0;
};

}  // namespace headloc
