#include "headloc/monitor/event_log.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <set>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {

std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), "\\u%04x", c);
          out += buf;
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

std::string json_faults(const std::vector<Fault>& faults) {
  std::string out = "[";
  for (std::size_t i = 0; i < faults.size(); ++i)
    out += (i ? ", " : "") + json_string(std::string(to_string(faults[i].code)));
  return out + "]";
}

std::string json_people(const std::vector<PersonStatus>& people) {
  std::ostringstream os;
  os << "[";
  for (std::size_t i = 0; i < people.size(); ++i) {
    const PersonStatus& p = people[i];
    os << (i ? ", " : "") << "{\"track\": " << p.track_id
       << ", \"source\": " << (p.from_head ? "\"head\"" : "\"foreground\"")
       << ", \"distance_m\": " << json_number(p.distance_m) << ", \"p_left\": ["
       << json_number(p.p_left[0]) << ", " << json_number(p.p_left[1]) << ", "
       << json_number(p.p_left[2]) << "]";
    if (p.coasting) os << ", \"predicted\": true";
    if (!p.zone.empty()) os << ", \"zone\": " << json_string(p.zone);
    os << "}";
  }
  os << "]";
  return os.str();
}

std::string status_line(const MonitorStep& step) {
  return "{\"frame\": " + json_string(step.frame) +
         ", \"state\": " + json_string(std::string(to_string(step.state))) +
         ", \"nearest_m\": " + (step.nearest_m ? json_number(*step.nearest_m) : "null") +
         ", \"faults\": " + json_faults(step.faults) + "}";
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

void EventLog::log(double t_s, const std::string& event, const std::string& fields) {
  file_.write("{\"t\": " + json_number(t_s) + ", \"event\": " + json_string(event) +
              (fields.empty() ? "" : ", " + fields) + "}");
}

void EventLog::log_step(const MonitorStep& step) {
  const std::string frame = "\"frame\": " + json_string(step.frame);
  // Faults appearing and clearing.
  std::map<FaultCode, std::string> now;
  for (const Fault& f : step.faults) now.emplace(f.code, f.detail);
  for (const auto& [code, detail] : now)
    if (!active_faults_.count(code))
      log(step.t_s, "fault",
          frame + ", \"code\": " + json_string(std::string(to_string(code))) +
              ", \"detail\": " + json_string(detail) + ", \"active\": true");
  for (const auto& [code, detail] : active_faults_)
    if (!now.count(code))
      log(step.t_s, "fault",
          frame + ", \"code\": " + json_string(std::string(to_string(code))) +
              ", \"detail\": " + json_string(detail) + ", \"active\": false");
  active_faults_ = std::move(now);
  for (const std::uint64_t id : step.tracks_born) {
    double distance = std::numeric_limits<double>::quiet_NaN();
    for (const PersonStatus& p : step.people)
      if (p.track_id == id) distance = p.distance_m;
    log(step.t_s, "track",
        frame + ", \"id\": " + std::to_string(id) +
            ", \"action\": \"born\", \"distance_m\": " + json_number(distance));
  }
  for (const std::uint64_t id : step.tracks_died)
    log(step.t_s, "track", frame + ", \"id\": " + std::to_string(id) + ", \"action\": \"died\"");
  if (step.reset_accepted)
    log(step.t_s, "reset",
        frame + ", \"accepted\": " + (*step.reset_accepted ? "true" : "false") +
            ", \"reason\": " + json_string(step.reset_reason));
  if (step.transition)
    log(step.t_s, "state",
        frame + ", \"from\": " + json_string(std::string(to_string(step.transition->from))) +
            ", \"to\": " + json_string(std::string(to_string(step.transition->to))) +
            ", \"reason\": " + json_string(step.transition->reason) +
            ", \"nearest_m\": " + (step.nearest_m ? json_number(*step.nearest_m) : "null") +
            ", \"people\": " + json_people(step.people) +
            ", \"faults\": " + json_faults(step.faults));
}

}  // namespace headloc
