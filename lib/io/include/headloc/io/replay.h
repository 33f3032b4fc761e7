// Replay folders (DESIGN.md): frames/NNNN_left.png and frames/NNNN_right.png (or .jpg), optional
// timestamps.csv ("frame,t_left_ns,t_right_ns"), optional rig.yml. A recorder writes the same.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "headloc/io/frame_source.h"

namespace headloc {

struct ReplayEntry {
  std::string name;  // "0007"
  std::filesystem::path left, right;
  std::optional<std::int64_t> t_left_ns, t_right_ns;  // from timestamps.csv
};

// Lists a replay folder, in frame number order (9999 before 10000). Throws FileError for a
// missing folder, no frames, a frame file that is not a number or cannot be read (a broken link, a
// symlink loop), two names for one frame number (7 and 0007), a left without a right (or the
// reverse), or a malformed timestamps.csv (naming the line): a row whose frame column (matched by
// number: 7 and 0007 alike) names no frame, or names one twice. A frame without a row has no
// recorded times.
std::vector<ReplayEntry> list_replay(const std::filesystem::path& dir);

struct ReplayOptions {
  // Delivery rate in frames per second; 0 = "max": every frame, as fast as the reader takes them.
  // At a fixed rate frames become due at t0 + i / fps like a live camera: a reader that is late
  // gets the newest due frame and the skipped ones are counted as dropped. Range [0, 1000].
  double rate_fps = 0;
  // Rebase timestamps onto the steady clock at the time of delivery (true), so that fault checks
  // on frame age behave as live; the recorded skew between left and right is kept. Default true.
  bool rebase_timestamps = true;
  // Frame rate assumed for recording_time_s when the folder has no timestamps.csv, (0, 1000].
  double nominal_fps = 30;
  void validate() const;
};

// Parses "--replay-rate": "max" or a positive number. Throws OptionError otherwise.
double parse_replay_rate(const std::string& text);

class ReplaySource : public FrameSource {
 public:
  ReplaySource(const std::filesystem::path& dir, ReplayOptions options = {});
  // A frame whose image does not decode intact (decode_image: a truncated or corrupt JPEG or PNG)
  // is delivered with StereoFrame::damage naming the file and the damage, that image empty; a
  // file that cannot be read at all throws FileError.
  FrameRead read(std::chrono::milliseconds timeout) override;
  SourceStats stats() const override { return stats_; }
  std::string describe() const override;
  std::size_t size() const { return entries_.size(); }
  // The folder's rig.yml, if any.
  std::optional<std::filesystem::path> rig_path() const;

 private:
  std::filesystem::path dir_;
  ReplayOptions options_;
  std::vector<ReplayEntry> entries_;
  std::size_t next_ = 0;
  bool started_ = false;
  std::optional<double> last_recording_time_s_;
  std::chrono::steady_clock::time_point t0_;
  SourceStats stats_;
};

// Writes a replay folder: frames/NNNN_left.png, NNNN_right.png and timestamps.csv (one line per
// frame, flushed). Creates the folder; refuses a folder that already holds frames (so a recording
// never mixes with an old one). Frames are numbered 0000, 0001, ... in write order.
class ReplayRecorder {
 public:
  explicit ReplayRecorder(const std::filesystem::path& dir, const std::string& extension = ".png");
  ~ReplayRecorder();
  ReplayRecorder(const ReplayRecorder&) = delete;
  ReplayRecorder& operator=(const ReplayRecorder&) = delete;
  // Writes one pair; returns its frame name. A damaged pair (StereoFrame::damage) is not written
  // (it has no intact images; the monitor's logs have it): returns "" and the recording goes on.
  std::string write(const StereoFrame& frame);
  // Copies a rig file in as rig.yml.
  void copy_rig(const std::filesystem::path& rig_file);
  std::size_t written() const { return count_; }

 private:
  std::filesystem::path dir_;
  std::string extension_;
  std::FILE* timestamps_ = nullptr;
  std::size_t count_ = 0;
};

}  // namespace headloc
