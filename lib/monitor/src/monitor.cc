#include "headloc/monitor/monitor.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>
#include <utility>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/zones.h"

namespace headloc {

Monitor::Monitor(const MonitorConfig& config, const Rig& rig,
                 std::optional<BackgroundModel> background)
    : config_(config),
      rig_(rig),
      floor_(resolve_floor_plane(config, rig.floor_plane)),
      floor_frame_(floor_, config.hazard_left),
      background_(std::move(background)),
      faults_(config.faults, &rig_),
      rig_check_(rig, config.faults.rig_check),
      tracker_(config.tracking),
      machine_(config.state_machine) {
  config_.validate();
  volume_suspect_.assign(config_.machine_volumes.size(), 1);  // nothing is known clear yet
  if (config_.separation && config_.separation->enabled) robot_speed_.emplace(*config_.separation);
}

void Monitor::robot_speed_reading(std::uint16_t speed_mm_s, std::uint16_t heartbeat, double t_s) {
  if (robot_speed_) robot_speed_->update(speed_mm_s, heartbeat, t_s);
}

std::optional<double> Monitor::speed_towards_hazard(std::uint64_t track_id) const {
  for (const Track& t : tracker_.tracks()) {
    if (t.id != track_id) continue;
    if (!t.confirmed) return std::nullopt;  // a new track's velocity is its prior, not a measure
    // On the floor, in the hazard's floor frame (origin at the hazard): minus the rate of change
    // of the floor distance.
    const cv::Vec2d xy = floor_frame_.to_floor(t.position());
    const cv::Vec3d v = t.velocity();
    const cv::Vec2d v_xy(v.dot(floor_frame_.x_axis()), v.dot(floor_frame_.y_axis()));
    const double r = cv::norm(xy);
    if (r < 1e-9) return cv::norm(v_xy);
    return -v_xy.dot(xy) / r;
  }
  return std::nullopt;
}

// The person with the least slack (distance - person_margin_m - their S_p) decides: STOP below
// 0, SLOW below slow_margin_m (separation_demand), and their terms are the step's. An unknown
// distance (NaN) is no slack at all: STOP.
void Monitor::separation_step(MonitorStep& out, std::string& reason) {
  const SeparationOptions& o = *config_.separation;
  SeparationStatus s;
  s.robot = robot_speed_->speed(out.t_s);
  s.margin_m = config_.person_margin_m;
  s.terms = protective_separation(o, std::nullopt, s.robot.mps);
  const PersonStatus* decisive = nullptr;
  double least_slack = 0;
  for (const PersonStatus& p : out.people) {
    const std::optional<double> v =
        p.from_head && p.track_id ? speed_towards_hazard(p.track_id) : std::nullopt;
    const SeparationTerms t = protective_separation(o, v, s.robot.mps);
    const double d = p.distance_m - config_.person_margin_m;
    const double slack = std::isnan(d) ? -std::numeric_limits<double>::infinity() : d - t.s_p;
    if (decisive && !(slack < least_slack)) continue;
    decisive = &p;
    least_slack = slack;
    s.terms = t;
    s.person_speed_mps = v;
    s.distance_m = p.distance_m;
    s.track_id = p.track_id;
    s.demand = separation_demand(o, t, d);
  }
  const SafetyState demanded = s.demand == SeparationDemand::kStop   ? SafetyState::kStop
                               : s.demand == SeparationDemand::kSlow ? SafetyState::kSlow
                                                                     : SafetyState::kClear;
  if (decisive && strictness(demanded) > strictness(out.zone_demand)) {
    out.zone_demand = demanded;
    std::ostringstream os;
    os << std::fixed << std::setprecision(2);
    if (decisive->from_head)
      os << "track " << decisive->track_id << (decisive->coasting ? " (predicted)" : "");
    else
      os << "person-sized foreground volume";
    const bool stop = s.demand == SeparationDemand::kStop;
    os << " at " << decisive->distance_m << " m, " << decisive->distance_m - config_.person_margin_m
       << " m with the person margin, "
       << (stop ? "nearer than" : "within slow_margin_m " + fixed(o.slow_margin_m, 2) + " m of")
       << " S_p (separation: " << s.terms << "; "
       << (s.robot.reported ? std::string("robot speed reported") : s.robot.why) << ")";
    reason = os.str();
  }
  out.separation = std::move(s);
}

// Tracking: heads are the measurements; the measurement itself gives the distance of a measured
// track (no filter lag), the prediction that of a coasting one. With attention on, the heads'
// poses go to the tracker with them (they never change association or positions).
void Monitor::track_heads(const PerceptionResult& perception, double t_s, MonitorStep& out) {
  std::vector<cv::Vec3d> measurements;
  std::vector<std::optional<PoseMeasurement>> poses;
  for (const HeadObservation& h : perception.heads) {
    measurements.push_back(h.center_left);
    poses.push_back(config_.attention ? h.pose : std::nullopt);
  }
  const TrackerUpdate upd = tracker_.update(t_s, measurements, poses);
  last_tracker_t_s_ = t_s;
  out.tracks_born = upd.born;
  out.tracks_died = upd.died;
  std::vector<char> measured(tracker_.tracks().size(), 0);
  for (std::size_t m = 0; m < measurements.size(); ++m) {
    const int k = upd.measurement_track[m];
    PersonStatus p;
    p.track_id = k >= 0 ? tracker_.tracks()[k].id : 0;
    if (k >= 0) measured[k] = 1;
    p.p_left = measurements[m];
    p.box = perception.heads[m].box;
    p.distance_m = floor_distance(config_.hazard_left, p.p_left, floor_);
    out.people.push_back(p);
  }
  for (std::size_t k = 0; k < tracker_.tracks().size(); ++k) {
    const Track& t = tracker_.tracks()[k];
    if (measured[k] || !t.confirmed) continue;
    PersonStatus p;
    p.track_id = t.id;
    p.p_left = t.position();
    p.distance_m = floor_distance(config_.hazard_left, p.p_left, floor_);
    p.coasting = true;
    out.people.push_back(p);
  }
}

// Attention (attention.h) per person after the zones: the counts, the changes against the last
// reported attention of each track, and the zone rule. Any exception makes every person unknown
// (never facing: the rule then applies to all of them).
void Monitor::attention_step(MonitorStep& out, std::string& reason) {
  const AttentionOptions& o = *config_.attention;
  AttentionStatus s;
  const cv::Vec3d up(floor_[0], floor_[1], floor_[2]);
  for (PersonStatus& p : out.people) {
    PersonAttention a;
    try {
      const Track* track = nullptr;
      if (p.from_head && p.track_id)
        for (const Track& t : tracker_.tracks())
          if (t.id == p.track_id) track = &t;
      a = judge_attention(track, config_.hazard_left, up, o);
      if (track && track->pose) p.pose_deg = track->pose->angles_deg();
    } catch (const std::exception&) {
      a = PersonAttention{};
    }
    p.attention = a;
    (a.attention == Attention::kFacing ? s.facing
     : a.attention == Attention::kAway ? s.away
                                       : s.unknown)++;
    const SafetyState zone_state = person_verdict(p).state;
    if (strictness(zone_state) >= strictness(SafetyState::kSlow) &&
        a.attention != Attention::kFacing)
      ++s.not_facing_in_slow_stop;
    if (p.from_head && p.track_id) {
      Attention& last = last_attention_[p.track_id];
      if (last != a.attention)
        s.changes.push_back({p.track_id, last, a.attention, a.angle_deg, p.distance_m});
      last = a.attention;
    }
    // The rule takes the person as reaching person_margin_m nearer, as the zones do.
    const SafetyState demanded =
        attention_demand(zone_state, p.distance_m - config_.person_margin_m, a.attention, o);
    if (strictness(demanded) > strictness(out.zone_demand)) {
      out.zone_demand = demanded;
      std::ostringstream os;
      os << std::fixed << std::setprecision(2);
      if (p.from_head)
        os << "track " << p.track_id << (p.coasting ? " (predicted)" : "");
      else
        os << "person-sized foreground volume";
      os << " at " << p.distance_m << " m, within attention.stricter_within_m "
         << o.stricter_within_m << " m, " << to_string(a.attention);
      if (a.angle_deg)
        os << " (" << std::setprecision(0) << *a.angle_deg << " deg from the hazard)";
      os << ": " << o.stricter_steps << (o.stricter_steps == 1 ? " level" : " levels")
         << " stricter than its zone (attention rule)";
      reason = os.str();
      s.rule_reason = reason;
    }
  }
  for (const std::uint64_t id : out.tracks_died) last_attention_.erase(id);
  out.attention = std::move(s);
}

SearchPlan Monitor::plan_search(double t_s) const {
  std::uint64_t index = 0;
  {
    std::lock_guard<std::mutex> lock(machine_mutex_);
    index = index_;
  }
  return headloc::plan_search(tracker_, t_s - last_tracker_t_s_, index, rig_.P1, rig_.image_size,
                              config_.roi);
}

MonitorStep Monitor::step(const StereoFrame& frame, const PerceptionResult* perception,
                          const std::string& perception_error, std::int64_t now_ns, double t_s) {
  return decide(assess(frame, perception, perception_error, now_ns, t_s));
}

// Presence without a face: every person-sized foreground blob nearer than the background.
void Monitor::add_foreground_people(const PerceptionResult& perception, MonitorStep& out) {
  if (background_ && config_.presence.min_volume_m3 > 0 && !perception.disparity.empty()) {
    try {
      const ForegroundResult fg =
          find_foreground(perception.disparity, *background_, rig_.Q, floor_, config_.hazard_left,
                          config_.presence, perception.disparity_valid);
      out.foreground_volume_m3 = fg.total_volume_m3;
      for (const ForegroundBlob& b : fg.blobs) {
        if (b.volume_m3 < config_.presence.min_volume_m3) continue;
        PersonStatus p;
        p.from_head = false;
        p.p_left = b.nearest_left;
        p.distance_m = b.nearest_distance_m;
        p.footprint_left = b.footprint_left;
        p.min_height_m = b.min_height_m;
        p.max_height_m = b.max_height_m;
        out.people.push_back(p);
      }
    } catch (const Error& e) {
      out.faults.push_back({FaultCode::kPerceptionError, std::string("presence: ") + e.what()});
    }
  }
}

MonitorStep Monitor::assess(const StereoFrame& frame, const PerceptionResult* perception,
                            const std::string& perception_error, std::int64_t now_ns, double t_s) {
  Stopwatch watch;
  MonitorStep out;
  out.frame = frame.name;
  out.t_s = t_s;
  bool reset = false;  // a reset is taken by the next assessed step, never kept for later
  {
    std::lock_guard<std::mutex> lock(machine_mutex_);
    reset = std::exchange(volume_reset_requested_, false);
  }
  if (!frame.damage.empty()) {
    // A damaged pair (a truncated or corrupt image, a buffer the driver flagged) is not looked at:
    // whatever the pipeline made of it, a person could be missing from it. FAULT for this frame;
    // the tracks coast until the next intact one.
    out.faults.push_back({FaultCode::kFrameCorrupt, frame.damage});
    machine_volume_status(out);
    out.monitor_ms = watch.elapsed_ms();
    return out;  // decide() applies the state machine
  }
  FrameFaultDetector::Input in;
  in.left = frame.left.empty() ? nullptr : &frame.left;
  in.right = frame.right.empty() ? nullptr : &frame.right;
  in.t_left_ns = frame.t_left_ns;
  in.t_right_ns = frame.t_right_ns;
  in.now_ns = now_ns;
  out.faults = faults_.check_frame(in);

  if (!perception) {
    out.faults.push_back({FaultCode::kPerceptionError,
                          "pipeline failed: " + (perception_error.empty() ? std::string("unknown")
                                                                          : perception_error)});
  } else {
    out.perception_ms = perception->time_ms;
    out.pose_errors = perception->pose_errors;
    std::optional<double> coverage = perception->disparity_coverage;
    if (!coverage && !perception->disparity.empty())
      coverage = disparity_coverage(perception->disparity, config_.presence.stride);
    for (Fault& f : faults_.check_result(coverage, perception->time_ms))
      out.faults.push_back(std::move(f));
    // Coverage per horizontal band: the intact top of a damaged frame must not hide a bottom
    // without any disparity. One disparity_collapsed fault is enough.
    const cv::Mat& measured_disparity =
        perception->disparity_valid.empty() ? perception->disparity : perception->disparity_valid;
    const bool collapsed = std::any_of(out.faults.begin(), out.faults.end(), [](const Fault& f) {
      return f.code == FaultCode::kDisparityCollapsed;
    });
    if (!collapsed && !measured_disparity.empty())
      for (Fault& f : faults_.check_bands(
               disparity_band_coverage(measured_disparity, config_.faults.coverage_bands,
                                       config_.presence.stride),
               measured_disparity.rows))
        out.faults.push_back(std::move(f));

    track_heads(*perception, t_s, out);
    add_foreground_people(*perception, out);
  }
  check_rig(frame, perception, out);
  relearn_step(perception, out);
  machine_volume_step(out, reset);
  // Zones.
  std::string reason;
  for (PersonStatus& p : out.people) {
    const ZoneVerdict v = person_verdict(p);
    if (v.zone) p.zone = v.zone->name;
    if (!out.nearest_m || p.distance_m < *out.nearest_m) out.nearest_m = p.distance_m;
    if (strictness(v.state) > strictness(out.zone_demand) || (v.zone && reason.empty())) {
      out.zone_demand = stricter(out.zone_demand, v.state);
      std::ostringstream os;
      os << std::fixed << std::setprecision(2);
      if (p.from_head)
        os << "track " << p.track_id << (p.coasting ? " (predicted)" : "");
      else
        os << "person-sized foreground volume";
      if (!p.machine_volume.empty())
        os << " (inside machine volume '" << p.machine_volume << "', suspect)";
      os << " at " << p.distance_m << " m in zone " << *v.zone;
      reason = os.str();
    }
  }
  if (robot_speed_) separation_step(out, reason);
  if (config_.attention && perception) attention_step(out, reason);
  out.zone_reason = reason;
  out.monitor_ms = watch.elapsed_ms();
  return out;
}

// A foreground blob is in a disc zone if its ranked nearest point is (presence.nearest_rank). A
// box zone is checked against every cell of its footprint: a cell is a square of cell_m around
// its point (in a basis of its own), so it touches the box if its point is within half a diagonal
// of it. Both take the person as reaching person_margin_m nearer than measured (config.h).
ZoneVerdict Monitor::person_verdict(const PersonStatus& p) const {
  const double reach_m = config_.person_margin_m;
  const double cell_margin_m = config_.presence.cell_m * std::sqrt(0.5) + reach_m;
  ZoneVerdict v = classify_floor_point(config_.zones, floor_frame_.to_floor(p.p_left), reach_m);
  for (const Zone& z : config_.zones) {
    if (!z.box || strictness(state_of(z.kind)) <= strictness(v.state)) continue;
    for (const cv::Vec3d& c : p.footprint_left)
      if (zone_contains(z, floor_frame_.to_floor(c), cell_margin_m)) {
        v = {state_of(z.kind), &z};
        break;
      }
  }
  return v;
}

void Monitor::machine_volume_status(MonitorStep& out) const {
  for (std::size_t k = 0; k < config_.machine_volumes.size(); ++k) {
    MachineVolumeStatus s;
    s.name = config_.machine_volumes[k].name;
    s.suspect = volume_suspect_[k] != 0;
    out.machine_volumes.push_back(std::move(s));
  }
}

// The latch of every machine volume (machine_volumes.h), in this order:
//  1. the people no volume can explain (heads, coasting tracks, blobs not wholly inside a volume)
//     make every volume they touch suspect;
//  2. a reset taken by this step clears the other suspect volumes, on a frame without a fault on
//     which none of those people demands STOP (the operator confirms the cell is clear; a person
//     in view in the stop zone says otherwise);
//  3. a blob inside a suspect volume is a person: it may touch, and so latch, another volume
//     (repeated until nothing changes);
//  4. the blobs inside volumes that are not suspect are the machine's: out of out.people.
void Monitor::machine_volume_step(MonitorStep& out, bool reset) {
  const std::vector<MachineVolume>& volumes = config_.machine_volumes;
  if (volumes.empty()) return;
  const double cell_m = config_.presence.cell_m;
  const std::size_t n = volumes.size();
  std::vector<std::vector<MachineVolumeStatus::Change>> changes(n);
  const auto latch = [&](std::size_t k, const std::string& reason) {
    if (volume_suspect_[k]) return;
    volume_suspect_[k] = 1;
    changes[k].push_back({"suspect", reason});
  };
  if (!volume_startup_reported_) {
    volume_startup_reported_ = true;
    for (std::size_t k = 0; k < n; ++k)
      changes[k].push_back(
          {"suspect",
           "start-up: nobody has confirmed the volume clear (the operator's reset does)"});
  }
  if (out.learned_background)
    for (std::size_t k = 0; k < n; ++k) latch(k, "the background was re-learned");
  // Each blob's floor cells, and the volume it lies wholly inside (-1: none).
  std::vector<std::vector<cv::Vec2d>> cells(out.people.size());
  std::vector<int> inside(out.people.size(), -1);
  for (std::size_t i = 0; i < out.people.size(); ++i) {
    const PersonStatus& p = out.people[i];
    if (p.from_head) continue;
    for (const cv::Vec3d& c : p.footprint_left) cells[i].push_back(floor_frame_.to_floor(c));
    for (std::size_t k = 0; k < n && inside[i] < 0; ++k)
      if (blob_inside_volume(volumes[k], cells[i], p.min_height_m, p.max_height_m, cell_m))
        inside[i] = static_cast<int>(k);
  }
  const auto describe = [&](const PersonStatus& p) {
    std::ostringstream os;
    os << std::fixed << std::setprecision(2);
    if (p.from_head)
      os << "track " << p.track_id << (p.coasting ? " (predicted)" : "") << " at " << p.distance_m
         << " m";
    else
      os << "person-sized foreground volume at " << p.distance_m << " m";
    return os.str();
  };
  // A person touches volume k.
  const auto touches = [&](std::size_t i, std::size_t k) {
    const PersonStatus& p = out.people[i];
    if (p.from_head)
      return point_touches_volume(volumes[k], floor_frame_.to_floor(p.p_left), cell_m);
    return blob_touches_volume(volumes[k], cells[i], cell_m);
  };
  // 1.
  std::vector<char> touched(n, 0);
  bool person_stop = false;
  for (std::size_t i = 0; i < out.people.size(); ++i) {
    if (inside[i] >= 0) continue;
    if (commands_stop(person_verdict(out.people[i]).state)) person_stop = true;
    for (std::size_t k = 0; k < n; ++k)
      if (touches(i, k)) {
        touched[k] = 1;
        latch(k, describe(out.people[i]) + " touches it");
      }
  }
  // 2.
  if (reset && out.faults.empty() && !person_stop)
    for (std::size_t k = 0; k < n; ++k)
      if (volume_suspect_[k] && !touched[k]) {
        volume_suspect_[k] = 0;
        changes[k].push_back({"cleared", "the operator's reset"});
      }
  // 3.
  for (bool changed = true; changed;) {
    changed = false;
    for (std::size_t i = 0; i < out.people.size(); ++i) {
      if (inside[i] < 0 || !volume_suspect_[inside[i]]) continue;
      for (std::size_t k = 0; k < n; ++k)
        if (!volume_suspect_[k] && touches(i, k)) {
          latch(k, describe(out.people[i]) + " inside suspect machine volume '" +
                       volumes[inside[i]].name + "' touches it");
          changed = true;
        }
    }
  }
  // 4.
  machine_volume_status(out);
  std::vector<PersonStatus> people;
  for (std::size_t i = 0; i < out.people.size(); ++i) {
    if (inside[i] >= 0 && !volume_suspect_[inside[i]]) {
      MachineVolumeStatus& s = out.machine_volumes[inside[i]];
      ++s.machine_blobs;
      s.machine_footprint_left.insert(s.machine_footprint_left.end(),
                                      out.people[i].footprint_left.begin(),
                                      out.people[i].footprint_left.end());
      continue;
    }
    if (inside[i] >= 0) out.people[i].machine_volume = volumes[inside[i]].name;
    people.push_back(std::move(out.people[i]));
  }
  out.people = std::move(people);
  for (std::size_t k = 0; k < n; ++k) out.machine_volumes[k].changes = std::move(changes[k]);
}

MonitorStep Monitor::step_without_frame(const std::vector<Fault>& faults, double t_s,
                                        const std::string& name) {
  MonitorStep out;
  out.frame = name;
  out.t_s = t_s;
  out.faults = faults;
  return decide(std::move(out));
}

MonitorStep Monitor::decide(MonitorStep out) {
  std::lock_guard<std::mutex> lock(machine_mutex_);
  out.index = index_++;
  out.transition =
      machine_.update(out.t_s, out.zone_demand, out.faults,
                      out.zone_reason.empty() ? "no person in any zone" : out.zone_reason);
  out.reset_accepted = machine_.last_reset_accepted();
  out.reset_reason = machine_.last_reset_reason();
  out.awaiting_reset = machine_.awaiting_reset();
  out.state = machine_.state();
  return out;
}

void Monitor::check_rig(const StereoFrame& frame, const PerceptionResult* perception,
                        MonitorStep& out) {
  const cv::Mat disparity = perception ? perception->disparity : cv::Mat();
  // The old background is no reference while a new one is being learned (the operator may
  // re-learn because the cell changed).
  const BackgroundModel* background = background_ && !learner_ ? &*background_ : nullptr;
  if (std::optional<Fault> f = rig_check_.update(frame.left, frame.right, disparity, background))
    out.faults.push_back(std::move(*f));
  out.rig_check = rig_check_.last();
}

void Monitor::relearn_step(const PerceptionResult* perception, MonitorStep& out) {
  std::optional<std::string> source;
  {
    std::lock_guard<std::mutex> lock(relearn_mutex_);
    source = std::exchange(relearn_request_, std::nullopt);
  }
  const int frames = config_.presence.learn_frames;
  if (source) {
    if (rig_check_.raised()) {
      out.relearn = {"refused", *source,
                     "rig_moved is active: a background learned through a moved camera would hide "
                     "the move; recalibrate or restore the camera first"};
    } else {
      out.relearn = {learner_ ? "restarted" : "started", *source,
                     "learning from the next " + std::to_string(frames) + " intact frames"};
      learner_.emplace(config_.presence);
      relearn_source_ = *source;
    }
  }
  if (!learner_) return;
  // Only an intact frame with a disparity and no fault of its own is learned (a black or frozen
  // frame is no picture of the empty cell).
  if (perception && !perception->disparity.empty() && out.faults.empty()) {
    try {
      learner_->add(perception->disparity, perception->disparity_valid);
    } catch (const Error& e) {
      out.relearn = {"refused", relearn_source_, std::string("learning failed: ") + e.what()};
      out.faults.push_back({FaultCode::kPerceptionError, std::string("relearn: ") + e.what()});
      learner_.reset();
      return;
    }
  }
  if (learner_->done()) {
    background_ = learner_->finish();
    learner_.reset();
    out.learned_background = background_;
    out.relearn = {"finished", relearn_source_,
                   "learned from " + std::to_string(background_->frames) + " frames"};
    return;  // the previous steps' FAULT holds through the restart interlock
  }
  out.faults.push_back(
      {FaultCode::kBackgroundRelearn,
       "re-learning the background of the empty cell: " + std::to_string(learner_->frames()) +
           " of " + std::to_string(frames) + " frames (asked by " + relearn_source_ + ")"});
}

void Monitor::request_relearn(std::string source) {
  std::lock_guard<std::mutex> lock(relearn_mutex_);
  relearn_request_ = std::move(source);
}

void Monitor::request_reset() {
  std::lock_guard<std::mutex> lock(machine_mutex_);
  machine_.request_reset();
  volume_reset_requested_ = !config_.machine_volumes.empty();
}

SafetyState Monitor::state() const {
  std::lock_guard<std::mutex> lock(machine_mutex_);
  return machine_.state();
}

}  // namespace headloc
