#include "headloc/io/frame_source.h"

#include <ostream>

namespace headloc {

std::string_view to_string(ReadStatus status) {
  switch (status) {
    case ReadStatus::kFrame:
      return "frame";
    case ReadStatus::kTimeout:
      return "timeout";
    case ReadStatus::kEnd:
      return "end";
    case ReadStatus::kLost:
      return "lost";
  }
  return "unknown";
}

std::ostream& operator<<(std::ostream& os, const SourceStats& s) {
  return os << "delivered " << s.delivered << ", dropped " << s.dropped << ", unpaired "
            << s.unpaired << ", driver dropped " << s.driver_dropped;
}

std::int64_t steady_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace headloc
