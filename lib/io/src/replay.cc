#include "headloc/io/replay.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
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

// A frame's number from its name or timestamps.csv's frame column: decimal digits only ("0007"
// and "7" are frame 7). nullopt for anything else.
std::optional<std::uint64_t> parse_frame_number(const std::string& text) {
  if (text.empty() || text.size() > 18) return std::nullopt;  // 18 digits fit in 64 bits
  std::uint64_t v = 0;
  for (const char c : text) {
    if (c < '0' || c > '9') return std::nullopt;
    v = 10 * v + static_cast<std::uint64_t>(c - '0');
  }
  return v;
}

std::vector<std::uint8_t> read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "cannot be read");
  std::vector<std::uint8_t> bytes{std::istreambuf_iterator<char>(in),
                                  std::istreambuf_iterator<char>()};
  if (in.bad()) throw FileError(path, "cannot be read");
  return bytes;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

}  // namespace

std::vector<ReplayEntry> list_replay(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw FileError(dir, "not a replay folder (no such directory)");
  const fs::path frames = dir / "frames";
  if (!fs::is_directory(frames, ec))
    throw FileError(dir, "not a replay folder: expected frames/NNNN_left.png and NNNN_right.png");
  // By frame number, so that 10000 follows 9999 (names are not all as wide).
  std::map<std::uint64_t, ReplayEntry> by_number;
  fs::directory_iterator it(frames, ec);
  if (ec) throw FileError(frames, "cannot be listed: " + ec.message());
  for (const fs::directory_iterator end; it != end; it.increment(ec)) {
    if (ec) throw FileError(frames, "cannot be listed: " + ec.message());
    const fs::path path = it->path();
    const std::string ext = path.extension().string();
    if (!is_image_extension(ext)) continue;
    const std::string stem = path.stem().string();
    auto ends = [&](const std::string& suffix) {
      return stem.size() > suffix.size() &&
             stem.compare(stem.size() - suffix.size(), suffix.size(), suffix) == 0;
    };
    const bool left = ends("_left");
    if (!left && !ends("_right")) continue;
    // A frame's file must be a readable regular file: a dangling link or a symlink loop is an
    // error here, not a frame that silently goes missing (or an exception nobody expects).
    const fs::file_status status = it->status(ec);
    if (ec) throw FileError(path, "cannot be read: " + ec.message());
    if (!fs::is_regular_file(status))
      throw FileError(path, fs::exists(status) ? "is not a regular file" : "is a broken link");
    const std::string name = stem.substr(0, stem.size() - (left ? 5 : 6));
    const std::optional<std::uint64_t> number = parse_frame_number(name);
    if (!number)
      throw FileError(path, "frame name '" + name +
                                "' is not a frame number (expected NNNN_left.png, NNNN_right.png)");
    ReplayEntry& entry = by_number[*number];
    if (!entry.name.empty() && entry.name != name)
      throw FileError(path, "is frame " + std::to_string(*number) + ", which is also named '" +
                                entry.name + "' in frames/ (one name per frame: 7 or 0007)");
    entry.name = name;
    (left ? entry.left : entry.right) = path;
  }
  std::vector<ReplayEntry> entries;
  for (auto& [number, entry] : by_number) {
    if (entry.left.empty())
      throw FileError(entry.right, "has no left partner (" + entry.name + "_left.png or .jpg)");
    if (entry.right.empty())
      throw FileError(entry.left, "has no right partner (" + entry.name + "_right.png or .jpg)");
    entries.push_back(entry);
  }
  if (entries.empty())
    throw FileError(frames, "holds no frames (expected NNNN_left.png and NNNN_right.png)");

  const fs::path csv = dir / "timestamps.csv";
  if (fs::exists(csv, ec)) {
    std::ifstream in(csv);
    if (!in) throw FileError(csv, "cannot be read");
    // Rows by frame number; a frame without a row has no recorded times (a recording cut off
    // between writing a pair and its row), but a row must name a frame, and only once.
    std::map<std::uint64_t, int> line_of;
    std::map<std::uint64_t, std::size_t> index_of;
    for (std::size_t i = 0; i < entries.size(); ++i)
      index_of[*parse_frame_number(entries[i].name)] = i;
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
      const std::string at = "line " + std::to_string(number) + ": ";
      if (cols.size() != 3)
        throw FileError(csv, at + "'" + line + "': expected frame,t_left_ns,t_right_ns");
      const std::optional<std::uint64_t> frame = parse_frame_number(cols[0]);
      if (!frame)
        throw FileError(csv, at + "frame = '" + cols[0] +
                                 "': expected a frame number (7 or 0007 for 0007_left.png)");
      const std::int64_t t_left = parse_int64(cols[1], csv, number, "t_left_ns");
      const std::int64_t t_right = parse_int64(cols[2], csv, number, "t_right_ns");
      const auto match = index_of.find(*frame);
      if (match == index_of.end())
        throw FileError(csv, at + "frame " + cols[0] + " matches no frame in frames/ (" +
                                 std::to_string(entries.size()) + " frames, " +
                                 entries.front().name + " to " + entries.back().name + ")");
      const auto [first, fresh] = line_of.emplace(*frame, number);
      if (!fresh)
        throw FileError(csv, at + "frame " + cols[0] + " is listed twice (first on line " +
                                 std::to_string(first->second) + ")");
      entries[match->second].t_left_ns = t_left;
      entries[match->second].t_right_ns = t_right;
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
  std::error_code ec;  // a broken link or a loop counts as present: reading it names the error
  if (fs::exists(fs::symlink_status(p, ec))) return p;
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
  // An image that does not decode intact (cut short, corrupt) is a damaged pair, delivered so
  // that the monitor faults on it; a file that cannot be read at all is an error (FileError).
  for (const auto& [path, image] :
       {std::pair{&e.left, &out.frame.left}, std::pair{&e.right, &out.frame.right}}) {
    const DecodedImage d = decode_image(read_bytes(*path), ImageMode::kColor);
    *image = d.image;
    if (d.error.empty()) continue;
    if (!out.frame.damage.empty()) out.frame.damage += "; ";
    out.frame.damage += path->string() + ": cannot decode image: " + d.error;
  }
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
  // The monitor's clock never runs backwards (a frame without a row amid recorded times, a
  // recorded clock that stepped back).
  if (last_recording_time_s_)
    out.frame.recording_time_s = std::max(*out.frame.recording_time_s, *last_recording_time_s_);
  last_recording_time_s_ = out.frame.recording_time_s;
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
  if (!frame.damage.empty()) return "";  // no intact images to keep; the logs have the frame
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
