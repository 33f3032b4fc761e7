// The per-frame monitor logic: tracking, presence, zones, faults and the state machine, without
// threads or I/O (run_monitor in runner.h adds those), so tests drive it frame by frame.
#pragma once

#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "headloc/core/rig.h"
#include "headloc/monitor/attention.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/faults.h"
#include "headloc/monitor/foreground.h"
#include "headloc/monitor/perception.h"
#include "headloc/monitor/rig_check.h"
#include "headloc/monitor/separation.h"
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
  double min_height_m = 0, max_height_m = 0;  // foreground only: the blob's, above the floor
  // Foreground only: the machine volume the blob lies in, which counts it as a person because it
  // is suspect (empty: the blob is not inside any volume).
  std::string machine_volume;
  // Attention on (config.attention): whether this person faces the hazard (attention.h; a
  // foreground volume is always unknown), and the track's smoothed pose (yaw, pitch, roll, degrees)
  // when it has one.
  std::optional<PersonAttention> attention;
  std::optional<cv::Vec3d> pose_deg;
};

// The attention of a step (config.attention on; attention.h).
struct AttentionStatus {
  // People in a slow or stop zone who do not face the hazard (away or unknown): Modbus register 7.
  int not_facing_in_slow_stop = 0;
  int facing = 0, away = 0, unknown = 0;  // people by attention
  // A head track's attention changed on this step (from "unknown" for a new track; none is
  // reported for a track that stays unknown).
  struct Change {
    std::uint64_t track_id = 0;
    Attention from = Attention::kUnknown, to = Attention::kUnknown;
    std::optional<double> angle_deg;
    double distance_m = 0;
  };
  std::vector<Change> changes;
  // The zone rule made the demand stricter on this step (why, else empty).
  std::string rule_reason;
};

// A machine volume's state on a step (config.machine_volumes; machine_volumes.h).
struct MachineVolumeStatus {
  std::string name;
  bool suspect = true;    // foreground inside it counts as a person
  int machine_blobs = 0;  // blobs inside it taken as the machine's (not people) on this step
  // The latch's changes on this step, in order: {"suspect" or "cleared", why} (a start-up
  // suspicion and a reset on the first step give both).
  struct Change {
    std::string change, reason;
  };
  std::vector<Change> changes;
  // The machine's blobs' floor cells (for the live view), left rectified frame, metres.
  std::vector<cv::Vec3d> machine_footprint_left;
};

struct MonitorStep {
  std::string frame;        // the frame's name
  std::uint64_t index = 0;  // frames stepped so far
  double t_s = 0;           // monitor time of the step
  SafetyState state = SafetyState::kFault;
  // What the zones demand, and with dynamic separation on (config.separation) the stricter of that
  // and the separation's demand.
  SafetyState zone_demand = SafetyState::kClear;
  std::optional<double> nearest_m;  // nearest person's floor distance to the hazard
  std::vector<Fault> faults;
  std::vector<PersonStatus> people;
  std::optional<StateTransition> transition;
  std::vector<std::uint64_t> tracks_born, tracks_died;
  std::optional<bool> reset_accepted;  // a pending reset request was accepted / refused
  std::string reset_reason;            // why ("accepted: ...", "refused: ..."), with reset_accepted
  bool awaiting_reset = false;         // STOP only waits for a reset (Modbus register 5)
  std::string zone_reason;             // why the zones demand zone_demand (empty: nobody in a zone)
  // Dynamic separation on a judged frame (config.separation on; not on a damaged frame or a step
  // without a frame): the terms of S_p, the robot speed used and the demand (separation.h).
  std::optional<SeparationStatus> separation;
  // Attention on (config.attention), on a judged frame: per person in people[].attention.
  std::optional<AttentionStatus> attention;
  // The perception's pose estimation errors of this frame (PerceptionResult::pose_errors: those
  // heads' attention is unknown); the event log reports them when they change.
  std::vector<std::string> pose_errors;
  double foreground_volume_m3 = 0;
  // One per config.machine_volumes entry, on every assessed step (empty without volumes).
  std::vector<MachineVolumeStatus> machine_volumes;
  RigCheckResult rig_check;  // the moved-camera check's evidence on this frame
  // A background re-learning this step started, refused or finished (empty: none): "started",
  // "restarted", "refused" or "finished", who asked, and why / how many frames.
  struct Relearn {
    std::string status, source, detail;
  };
  std::optional<Relearn> relearn;
  // Set on the step whose frame finished a re-learning: the new background (the run writes it to
  // the config's background file).
  std::optional<BackgroundModel> learned_background;
  double perception_ms = 0;  // the pipeline's time for this frame
  double monitor_ms = 0;     // this step's own time
};

class Monitor {
 public:
  // background: the learned empty cell (nullopt: presence without a face is off).
  Monitor(const MonitorConfig& config, const Rig& rig, std::optional<BackgroundModel> background);

  // Where the pipeline should search the next frame (taken at monitor time t_s).
  SearchPlan plan_search(double t_s) const;

  // One processed frame: decide(assess(...)). perception is nullptr if the pipeline threw
  // (perception_error says why). now_ns is the steady clock when judged; t_s the monitor's time
  // (seconds) for the hold timer.
  MonitorStep step(const StereoFrame& frame, const PerceptionResult* perception,
                   const std::string& perception_error, std::int64_t now_ns, double t_s);
  // The judgement of one frame without the state machine: faults, people, zone demand (the
  // returned step's state is not set). The run loop adds its own faults (watchdog, overrun of the
  // whole step) before decide(). One thread at a time (the processing thread).
  MonitorStep assess(const StereoFrame& frame, const PerceptionResult* perception,
                     const std::string& perception_error, std::int64_t now_ns, double t_s);
  // Applies the one state machine to an assessed step: index, transition, state, reset.
  // Thread-safe, and quick: the watchdog steps the machine from its own thread while the
  // processing thread may be stuck inside perception or assess().
  MonitorStep decide(MonitorStep step);
  // A step without a frame: the source timed out or was lost, or the watchdog tripped (faults say
  // which). Thread-safe, like decide().
  MonitorStep step_without_frame(const std::vector<Fault>& faults, double t_s,
                                 const std::string& name);

  // Thread-safe. Asks to re-learn the background of the empty cell from the next
  // presence.learn_frames intact frames (source says who asked: "modbus 127.0.0.1:40312", "mqtt",
  // "signal"); the next assess() takes it. While it learns, every step carries the
  // background_relearn fault (FAULT: the robot stays stopped, and the restart interlock needs a
  // reset afterwards). Refused while rig_moved is active: a background learned through a moved
  // camera would hide the move from the background check.
  void request_relearn(std::string source);
  bool relearning() const { return learner_.has_value(); }
  const std::optional<BackgroundModel>& background() const { return background_; }

  // The robot registers the PLC wrote (Modbus 10 and 11), read at monitor time t_s: fed to the
  // RobotSpeedWatch of dynamic separation (ignored when it is off). The processing thread, before
  // assess() of the frame judged at t_s.
  void robot_speed_reading(std::uint16_t speed_mm_s, std::uint16_t heartbeat, double t_s);
  bool separation_enabled() const { return robot_speed_.has_value(); }

  // Thread-safe. The operator's reset: the state machine's (consumed by the next decide()) and the
  // machine volumes' (consumed by the next assess(): every suspect volume no person touches is
  // cleared, on a frame without a fault on which no person demands STOP).
  void request_reset();
  // Whether each machine volume is suspect now (config order). Processing thread.
  const std::vector<char>& machine_volumes_suspect() const { return volume_suspect_; }
  SafetyState state() const;
  const KalmanTracker& tracker() const { return tracker_; }
  const cv::Vec4d& floor_plane() const { return floor_; }
  const FloorFrame& floor_frame() const { return floor_frame_; }
  const Rig& rig() const { return rig_; }
  const MonitorConfig& config() const { return config_; }

 private:
  MonitorConfig config_;
  Rig rig_;
  cv::Vec4d floor_;
  FloorFrame floor_frame_;
  std::optional<BackgroundModel> background_;
  FrameFaultDetector faults_;
  RigCheck rig_check_;
  std::mutex relearn_mutex_;                    // guards relearn_request_
  std::optional<std::string> relearn_request_;  // who asked, until assess() takes it
  std::optional<BackgroundLearner> learner_;    // while re-learning
  std::string relearn_source_;
  KalmanTracker tracker_;
  mutable std::mutex machine_mutex_;  // guards machine_ and index_ (the watchdog steps too)
  SafetyStateMachine machine_;
  std::uint64_t index_ = 0;
  double last_tracker_t_s_ = 0;
  std::optional<RobotSpeedWatch> robot_speed_;  // dynamic separation on
  // Machine volumes: the latch per volume (1 = suspect; all at start-up), the reset request the
  // next assess() takes (guarded by machine_mutex_), and whether the start-up suspicion was
  // reported yet.
  std::vector<char> volume_suspect_;
  bool volume_reset_requested_ = false;
  bool volume_startup_reported_ = false;
  std::map<std::uint64_t, Attention> last_attention_;  // per head track, as last reported

  void add_foreground_people(const PerceptionResult& perception, MonitorStep& out);
  // Machine volumes on an assessed step: the latch, the reset, and the machine's blobs taken out
  // of out.people (reset: a reset request was taken by this step).
  void machine_volume_step(MonitorStep& out, bool reset);
  void machine_volume_status(MonitorStep& out) const;
  // The zone a person is in (the person margin and, for a blob, every footprint cell applied).
  ZoneVerdict person_verdict(const PersonStatus& p) const;
  void check_rig(const StereoFrame& frame, const PerceptionResult* perception, MonitorStep& out);
  void relearn_step(const PerceptionResult* perception, MonitorStep& out);
  // Dynamic separation: S_p per person, the demand joined to out.zone_demand (the stricter).
  void separation_step(MonitorStep& out, std::string& reason);
  // Tracking of the frame's heads (with their poses when attention is on): the people of out.
  void track_heads(const PerceptionResult& perception, double t_s, MonitorStep& out);
  // Attention per person, its changes and the zone rule's demand joined to out.zone_demand (the
  // stricter). Never throws: a failure makes every person's attention unknown.
  void attention_step(MonitorStep& out, std::string& reason);
  // A head track's speed towards the hazard on the floor, m/s (none: no confirmed track).
  std::optional<double> speed_towards_hazard(std::uint64_t track_id) const;
};

}  // namespace headloc
