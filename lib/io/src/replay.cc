#include "headloc/io/replay.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {

namespace fs = std::filesystem;

namespace {

bool is_image_extension(const std::string& ext) {
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

std::int64_t parse_int64(const std::string& text, const fs::path& file, int line,
                         const std::string& column) {
  std::size_t used = 0;
  long long v = 0;
  try {
    v = std::stoll(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size())
    throw FileError(file, "line " + std::to_string(line) + ": " + column + " = '" + text +
                              "': expected an integer number of nanoseconds");
  return v;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

}  // namespace

std::vector<ReplayEntry> list_replay(const fs::path& dir) {
  if (!fs::is_directory(dir)) throw FileError(dir, "not a replay folder (no such directory)");
  const fs::path frames = dir / "frames";
  if (!fs::is_directory(frames))
    throw FileError(dir, "not a replay folder: expected frames/NNNN_left.png and NNNN_right.png");
  std::map<std::string, ReplayEntry> by_name;
  for (const auto& e : fs::directory_iterator(frames)) {
    if (!e.is_regular_file()) continue;
    const std::string ext = e.path().extension().string();
    if (!is_image_extension(ext)) continue;
    const std::string stem = e.path().stem().string();
    auto ends = [&](const std::string& suffix) {
      return stem.size() > suffix.size() &&
             stem.compare(stem.size() - suffix.size(), suffix.size(), suffix) == 0;
    };
    if (ends("_left")) {
      auto& entry = by_name[stem.substr(0, stem.size() - 5)];
      entry.left = e.path();
    } else if (ends("_right")) {
      auto& entry = by_name[stem.substr(0, stem.size() - 6)];
      entry.right = e.path();
    }
  }
  std::vector<ReplayEntry> entries;
  for (auto& [name, entry] : by_name) {
    entry.name = name;
    if (entry.left.empty())
      throw FileError(entry.right, "has no left partner (" + name + "_left.png or .jpg)");
    if (entry.right.empty())
      throw FileError(entry.left, "has no right partner (" + name + "_right.png or .jpg)");
    entries.push_back(entry);
  }
  if (entries.empty())
    throw FileError(frames, "holds no frames (expected NNNN_left.png and NNNN_right.png)");

  const fs::path csv = dir / "timestamps.csv";
  if (fs::exists(csv)) {
    std::ifstream in(csv);
    if (!in) throw FileError(csv, "cannot be read");
    std::map<std::string, std::pair<std::int64_t, std::int64_t>> times;
    std::string line;
    int number = 0;
    while (std::getline(in, line)) {
      ++number;
      line = trim(line);
      if (line.empty()) continue;
      if (number == 1 && line.rfind("frame", 0) == 0) continue;  // header
      std::vector<std::string> cols;
      std::stringstream ss(line);
      std::string col;
      while (std::getline(ss, col, ',')) cols.push_back(trim(col));
      if (cols.size() != 3)
        throw FileError(csv, "line " + std::to_string(number) + ": '" + line +
                                 "': expected frame,t_left_ns,t_right_ns");
      times[cols[0]] = {parse_int64(cols[1], csv, number, "t_left_ns"),
                        parse_int64(cols[2], csv, number, "t_right_ns")};
    }
    for (ReplayEntry& e : entries) {
      const auto it = times.find(e.name);
      if (it == times.end()) continue;
      e.t_left_ns = it->second.first;
      e.t_right_ns = it->second.second;
    }
  }
  return entries;
}

void ReplayOptions::validate() const {
  require_option(std::isfinite(rate_fps) && rate_fps >= 0 && rate_fps <= 1000, "replay_rate",
                 std::to_string(rate_fps), "'max' or 0 < fps <= 1000");
  require_option(std::isfinite(nominal_fps) && nominal_fps > 0 && nominal_fps <= 1000,
                 "nominal_fps", std::to_string(nominal_fps), "0 < fps <= 1000");
}

double parse_replay_rate(const std::string& text) {
  if (text == "max") return 0;
  std::size_t used = 0;
  double fps = -1;
  try {
    fps = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  require_option(used == text.size() && used > 0 && std::isfinite(fps) && fps > 0 && fps <= 1000,
                 "--replay-rate", text, "'max' or a frame rate in (0, 1000] fps");
  return fps;
}

ReplaySource::ReplaySource(const fs::path& dir, ReplayOptions options)
    : dir_(dir), options_(options), entries_(list_replay(dir)) {
  options_.validate();
}

std::optional<fs::path> ReplaySource::rig_path() const {
  const fs::path p = dir_ / "rig.yml";
  if (fs::exists(p)) return p;
  return std::nullopt;
}

std::string ReplaySource::describe() const {
  std::ostringstream os;
  os << "replay " << dir_.string() << " (" << entries_.size() << " frames, ";
  if (options_.rate_fps > 0)
    os << options_.rate_fps << " fps)";
  else
    os << "max rate)";
  return os.str();
}

FrameRead ReplaySource::read(std::chrono::milliseconds timeout) {
  FrameRead out;
  if (next_ >= entries_.size()) {
    out.status = ReadStatus::kEnd;
    return out;
  }
  const auto now = std::chrono::steady_clock::now();
  if (!started_) {
    started_ = true;
    t0_ = now;
  }
  if (options_.rate_fps > 0) {
    const double period_s = 1.0 / options_.rate_fps;
    const double since = std::chrono::duration<double>(now - t0_).count();
    // The newest frame already due; frames due before it were missed by a late reader.
    const auto due = static_cast<std::size_t>(std::floor(since / period_s));
    if (due > next_) {
      const std::size_t newest = std::min(due, entries_.size() - 1);
      stats_.dropped += newest - next_;
      next_ = newest;
    } else if (due < next_) {
      const auto when =
          t0_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                    std::chrono::duration<double>(period_s * static_cast<double>(next_)));
      if (when - now > timeout) {
        std::this_thread::sleep_for(timeout);
        out.status = ReadStatus::kTimeout;
        return out;
      }
      std::this_thread::sleep_until(when);
    }
  }
  const ReplayEntry& e = entries_[next_];
  out.frame.left = load_image(e.left, ImageMode::kColor);
  out.frame.right = load_image(e.right, ImageMode::kColor);
  out.frame.name = e.name;
  out.frame.sequence = stats_.delivered;
  const std::int64_t now_ns = steady_now_ns();
  if (options_.rebase_timestamps || !e.t_left_ns) {
    const std::int64_t skew = e.t_left_ns ? *e.t_right_ns - *e.t_left_ns : 0;
    out.frame.t_left_ns = now_ns;
    out.frame.t_right_ns = now_ns + skew;
  } else {
    out.frame.t_left_ns = *e.t_left_ns;
    out.frame.t_right_ns = *e.t_right_ns;
  }
  if (e.t_left_ns && entries_.front().t_left_ns)
    out.frame.recording_time_s =
        static_cast<double>(*e.t_left_ns - *entries_.front().t_left_ns) * 1e-9;
  else
    out.frame.recording_time_s = static_cast<double>(next_) / options_.nominal_fps;
  ++next_;
  ++stats_.delivered;
  out.status = ReadStatus::kFrame;
  return out;
}

ReplayRecorder::ReplayRecorder(const fs::path& dir, const std::string& extension)
    : dir_(dir), extension_(extension) {
  require_option(extension == ".png" || extension == ".jpg", "record extension", extension,
                 "'.png' or '.jpg'");
  std::error_code ec;
  fs::create_directories(dir / "frames", ec);
  if (ec) throw FileError(dir, "cannot create the recording folder: " + ec.message());
  for (const auto& e : fs::directory_iterator(dir / "frames"))
    if (is_image_extension(e.path().extension().string()))
      throw FileError(dir, "already holds a recording (frames/ is not empty); choose a new folder");
  const fs::path csv = dir / "timestamps.csv";
  timestamps_ = std::fopen(csv.c_str(), "w");
  if (!timestamps_) throw FileError(csv, "cannot be written");
  std::fputs("frame,t_left_ns,t_right_ns\n", timestamps_);
  std::fflush(timestamps_);
}

ReplayRecorder::~ReplayRecorder() {
  if (timestamps_) std::fclose(timestamps_);
}

std::string ReplayRecorder::write(const StereoFrame& frame) {
  char name[32];
  std::snprintf(name, sizeof(name), "%04zu", count_);
  save_image(dir_ / "frames" / (std::string(name) + "_left" + extension_), frame.left);
  save_image(dir_ / "frames" / (std::string(name) + "_right" + extension_), frame.right);
  std::fprintf(timestamps_, "%s,%lld,%lld\n", name, static_cast<long long>(frame.t_left_ns),
               static_cast<long long>(frame.t_right_ns));
  std::fflush(timestamps_);
  ++count_;
  return name;
}

void ReplayRecorder::copy_rig(const fs::path& rig_file) {
  std::error_code ec;
  fs::copy_file(rig_file, dir_ / "rig.yml", fs::copy_options::overwrite_existing, ec);
  if (ec) throw FileError(rig_file, "cannot be copied into the recording: " + ec.message());
}

}  // namespace headloc
