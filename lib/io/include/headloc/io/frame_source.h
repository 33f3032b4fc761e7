// Stereo frame sources: the small interface every camera, replay and test source implements
// (Pangolin's VideoInterface without its global registry).
#pragma once

#include <chrono>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace headloc {

// One stereo pair as captured (raw, not rectified).
struct StereoFrame {
  cv::Mat left, right;         // 8-bit BGR (or grey)
  std::int64_t t_left_ns = 0;  // capture times, nanoseconds, steady (CLOCK_MONOTONIC) clock
  std::int64_t t_right_ns = 0;
  std::string name;            // replay frame name ("0007") or sequence number
  std::uint64_t sequence = 0;  // pairs delivered by the source before this one
  // Replays only: the frame's time in the recording (seconds since its first frame), so that
  // timing logic (hold times) gives the same result at any replay speed. Unset for live cameras.
  std::optional<double> recording_time_s;
  // Why this pair is not a faithful capture, empty when it is: an image that did not decode
  // intact (a truncated or corrupt JPEG, decode_image), a buffer the driver flagged as damaged
  // (V4L2_BUF_FLAG_ERROR), a short buffer. A damaged image may be empty. Such a pair is still
  // delivered (not skipped), so that the monitor goes to FAULT for it (frame_corrupt) and logs it.
  std::string damage = {};
};

enum class ReadStatus {
  kFrame,    // frame holds a new pair
  kTimeout,  // nothing new within the timeout (live sources); try again
  kEnd,      // the source is finished (end of a replay)
  kLost,     // the source failed (camera unplugged, stream error); message says why
};
std::string_view to_string(ReadStatus status);

struct FrameRead {
  ReadStatus status = ReadStatus::kTimeout;
  StereoFrame frame;    // valid when status == kFrame
  std::string message;  // why, when status == kLost
};

struct SourceStats {
  std::uint64_t delivered = 0;  // pairs returned
  std::uint64_t dropped = 0;    // pairs skipped because the reader was late (fixed-rate sources)
  std::uint64_t unpaired = 0;   // single frames discarded for lack of a partner within max skew
  std::uint64_t driver_dropped = 0;  // frames the driver lost (sequence gaps)
};
std::ostream& operator<<(std::ostream& os, const SourceStats& stats);

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Waits at most timeout for the next pair. Never throws for an expected outcome (timeout, end,
  // a lost camera); throws Error only for bad input found while reading (an unreadable file).
  virtual FrameRead read(std::chrono::milliseconds timeout) = 0;
  virtual SourceStats stats() const = 0;
  // Human-readable description for logs ("replay /data/walk (120 frames, 30 fps)").
  virtual std::string describe() const = 0;
  // Releases the devices (a lost camera's file descriptors, so that the kernel can give the
  // replugged camera its old device node); read() returns kLost after it. Default: nothing.
  virtual void close() {}
};

// Nanoseconds on the steady clock (the clock frame timestamps use).
std::int64_t steady_now_ns();

}  // namespace headloc
