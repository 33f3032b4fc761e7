#include "headloc/monitor/event_log.h"

#include <cerrno>
#include <cmath>
#include <cstring>

#include "headloc/core/error.h"

namespace headloc {

namespace {

using Json = nlohmann::ordered_json;

void append_json(std::string& out, const Json& j) {
  if (j.is_object() || j.is_array()) {
    const bool object = j.is_object();
    out += object ? '{' : '[';
    bool first = true;
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (!first) out += ", ";
      first = false;
      if (object) {
        out += Json(it.key()).dump(-1, ' ', false, Json::error_handler_t::replace);
        out += ": ";
      }
      append_json(out, *it);
    }
    out += object ? '}' : ']';
    return;
  }
  out += j.dump(-1, ' ', false, Json::error_handler_t::replace);
}

std::string state_text(SafetyState s) { return std::string(to_string(s)); }

}  // namespace

std::string json_text(const Json& j) {
  std::string out;
  append_json(out, j);
  return out;
}

Json json_of(const std::vector<Fault>& faults) {
  Json out = Json::array();
  for (const Fault& f : faults) out.push_back(std::string(to_string(f.code)));
  return out;
}

Json json_of(const std::optional<double>& metres) {
  return metres ? Json(round_to(*metres, 3)) : Json(nullptr);
}

Json json_of(const std::vector<PersonStatus>& people) {
  Json out = Json::array();
  for (const PersonStatus& p : people) {
    Json j{
        {"track", p.track_id},
        {"source", p.from_head ? "head" : "foreground"},
        {"distance_m", round_to(p.distance_m, 3)},
        {"p_left", {round_to(p.p_left[0], 3), round_to(p.p_left[1], 3), round_to(p.p_left[2], 3)}}};
    if (p.coasting) j["predicted"] = true;
    if (!p.zone.empty()) j["zone"] = p.zone;
    if (!p.machine_volume.empty()) j["machine_volume"] = p.machine_volume;
    if (p.attention) {
      j["attention"] = to_string(p.attention->attention);
      j["attention_angle_deg"] =
          p.attention->angle_deg ? Json(round_to(*p.attention->angle_deg, 1)) : Json(nullptr);
    }
    if (p.pose_deg)
      j["pose_deg"] = {round_to((*p.pose_deg)[0], 1), round_to((*p.pose_deg)[1], 1),
                       round_to((*p.pose_deg)[2], 1)};
    out.push_back(std::move(j));
  }
  return out;
}

Json json_of(const SeparationStatus& s) {
  const SeparationTerms& t = s.terms;
  return Json{{"s_p", round_to(t.s_p, 3)},
              {"s_h", round_to(t.s_h, 3)},
              {"s_r", round_to(t.s_r, 3)},
              {"s_s", round_to(t.s_s, 3)},
              {"c", round_to(t.c, 3)},
              {"z_d", round_to(t.z_d, 3)},
              {"z_r", round_to(t.z_r, 3)},
              {"v_h", round_to(t.v_h, 3)},
              {"v_r", round_to(t.v_r, 3)},
              {"v_r_reported", s.robot.reported},
              {"v_r_why", s.robot.why},
              {"person_speed_mps", json_of(s.person_speed_mps)},
              {"distance_m", json_of(s.distance_m)},
              {"person_margin_m", round_to(s.margin_m, 3)},
              {"track", s.track_id},
              {"demand", std::string(to_string(s.demand))}};
}

Json json_of(const std::vector<MachineVolumeStatus>& volumes) {
  Json out = Json::array();
  for (const MachineVolumeStatus& v : volumes)
    out.push_back(
        Json{{"name", v.name}, {"suspect", v.suspect}, {"machine_blobs", v.machine_blobs}});
  return out;
}

Json json_of(const AttentionStatus& a, const std::vector<PersonStatus>& people) {
  Json list = Json::array();
  for (const PersonStatus& p : people) {
    if (!p.attention) continue;
    Json j{{"track", p.track_id},
           {"attention", to_string(p.attention->attention)},
           {"angle_deg",
            p.attention->angle_deg ? Json(round_to(*p.attention->angle_deg, 1)) : Json(nullptr)},
           {"distance_m", round_to(p.distance_m, 3)}};
    if (p.pose_deg)
      j["pose_deg"] = {round_to((*p.pose_deg)[0], 1), round_to((*p.pose_deg)[1], 1),
                       round_to((*p.pose_deg)[2], 1)};
    list.push_back(std::move(j));
  }
  Json out{{"not_facing_in_slow_stop", a.not_facing_in_slow_stop},
           {"facing", a.facing},
           {"away", a.away},
           {"unknown", a.unknown},
           {"people", std::move(list)}};
  if (!a.rule_reason.empty()) out["rule"] = a.rule_reason;
  return out;
}

Json json_of(const AttentionStatus::Change& c) {
  return Json{{"track", c.track_id},
              {"from", to_string(c.from)},
              {"to", to_string(c.to)},
              {"angle_deg", c.angle_deg ? Json(round_to(*c.angle_deg, 1)) : Json(nullptr)},
              {"distance_m", round_to(c.distance_m, 3)}};
}

std::string json_string(const std::string& s) { return json_text(Json(s)); }
std::string json_faults(const std::vector<Fault>& faults) { return json_text(json_of(faults)); }
std::string json_people(const std::vector<PersonStatus>& people) {
  return json_text(json_of(people));
}

std::string status_line(const MonitorStep& step) {
  Json line{{"frame", step.frame},
            {"state", state_text(step.state)},
            {"nearest_m", json_of(step.nearest_m)},
            {"faults", json_of(step.faults)}};
  if (step.separation) line["separation"] = json_of(*step.separation);
  if (!step.machine_volumes.empty()) line["machine_volumes"] = json_of(step.machine_volumes);
  if (step.attention) line["attention"] = json_of(*step.attention, step.people);
  return json_text(line);
}

std::string iso8601_utc(std::timespec wall) {
  std::tm utc{};
  const std::time_t seconds = wall.tv_sec;
  gmtime_r(&seconds, &utc);
  char text[40];
  const std::size_t n = std::strftime(text, sizeof(text), "%Y-%m-%dT%H:%M:%S", &utc);
  std::snprintf(text + n, sizeof(text) - n, ".%03ldZ", static_cast<long>(wall.tv_nsec / 1000000));
  return text;
}

std::string iso8601_utc_now() {
  std::timespec now{};
  std::timespec_get(&now, TIME_UTC);
  return iso8601_utc(now);
}

Json event_json(double t_s, const std::string& event, const Json& fields, bool with_wall) {
  Json out{{"t", round_to(t_s, 3)}};
  if (with_wall) out["wall"] = iso8601_utc_now();
  out["event"] = event;
  if (fields.is_object())
    for (auto it = fields.begin(); it != fields.end(); ++it) out[it.key()] = *it;
  return out;
}

JsonLinesFile::JsonLinesFile(const std::filesystem::path& path, bool truncate) : path_(path) {
  file_ = std::fopen(path.c_str(), truncate ? "w" : "a");
  if (!file_)
    throw FileError(path, std::string("cannot be opened for writing: ") + std::strerror(errno));
}

JsonLinesFile::~JsonLinesFile() {
  if (file_) std::fclose(file_);
}

void JsonLinesFile::write(const std::string& json_object) {
  // A line that did not reach the file is a fault, never ignored: a full disk (or /dev/full) shows
  // at the flush at the latest. The stream stays in error, so every later write throws too.
  errno = 0;
  const bool ok = std::fputs(json_object.c_str(), file_) >= 0 && std::fputc('\n', file_) != EOF &&
                  std::fflush(file_) == 0 && !std::ferror(file_);
  if (!ok) {
    const int e = errno;
    throw OutputError(path_.string() + ": cannot be written (line " + std::to_string(lines_ + 1) +
                      "): " + (e ? std::strerror(e) : "write error"));
  }
  ++lines_;
}

void EventLog::log(double t_s, const std::string& event, const Json& fields) {
  file_.write(json_text(event_json(t_s, event, fields, true)));
}

void EventLog::log(double t_s, const std::string& event, const std::string& fields) {
  Json parsed;
  try {
    parsed = Json::parse("{" + fields + "}");
  } catch (const Json::exception& e) {
    throw Error("event '" + event + "': fields '" + fields +
                "' are not a JSON object body: " + e.what());
  }
  log(t_s, event, parsed);
}

void EventLog::log_step(const MonitorStep& step) {
  // Faults appearing and clearing.
  std::map<FaultCode, std::string> now;
  for (const Fault& f : step.faults) now.emplace(f.code, f.detail);
  const auto fault = [&](FaultCode code, const std::string& detail, bool active) {
    log(step.t_s, "fault",
        Json{{"frame", step.frame},
             {"code", std::string(to_string(code))},
             {"detail", detail},
             {"active", active}});
  };
  for (const auto& [code, detail] : now)
    if (!active_faults_.count(code)) fault(code, detail, true);
  for (const auto& [code, detail] : active_faults_)
    if (!now.count(code)) fault(code, detail, false);
  active_faults_ = std::move(now);
  for (const std::uint64_t id : step.tracks_born) {
    std::optional<double> distance;
    for (const PersonStatus& p : step.people)
      if (p.track_id == id) distance = p.distance_m;
    log(step.t_s, "track",
        Json{{"frame", step.frame},
             {"id", id},
             {"action", "born"},
             {"distance_m", json_of(distance)}});
  }
  for (const std::uint64_t id : step.tracks_died)
    log(step.t_s, "track", Json{{"frame", step.frame}, {"id", id}, {"action", "died"}});
  if (step.separation && robot_speed_reported_ != step.separation->robot.reported) {
    robot_speed_reported_ = step.separation->robot.reported;
    log(step.t_s, "robot_speed",
        Json{{"frame", step.frame},
             {"reported", step.separation->robot.reported},
             {"v_r", round_to(step.separation->robot.mps, 3)},
             {"why", step.separation->robot.why}});
  }
  for (const MachineVolumeStatus& v : step.machine_volumes)
    for (const MachineVolumeStatus::Change& c : v.changes)
      log(step.t_s, "machine_volume_" + c.change,
          Json{{"frame", step.frame}, {"name", v.name}, {"reason", c.reason}});
  if (step.attention)
    for (const AttentionStatus::Change& c : step.attention->changes) {
      Json j{{"frame", step.frame}};
      j.update(json_of(c));
      log(step.t_s, "attention", j);
    }
  // Pose estimation errors (an aid: those heads' attention is unknown, nothing else changes):
  // logged when the frame's set of errors changes, so one error repeated every frame is one line,
  // and once more, empty, when they stop.
  if (step.pose_errors != pose_errors_) {
    pose_errors_ = step.pose_errors;
    log(step.t_s, "pose_error",
        Json{{"frame", step.frame}, {"errors", pose_errors_}, {"active", !pose_errors_.empty()}});
  }
  if (step.reset_accepted)
    log(step.t_s, "reset",
        Json{{"frame", step.frame},
             {"accepted", *step.reset_accepted},
             {"reason", step.reset_reason}});
  if (step.transition)
    log(step.t_s, "state",
        Json{{"frame", step.frame},
             {"from", state_text(step.transition->from)},
             {"to", state_text(step.transition->to)},
             {"reason", step.transition->reason},
             {"nearest_m", json_of(step.nearest_m)},
             {"people", json_of(step.people)},
             {"faults", json_of(step.faults)}});
}

}  // namespace headloc
