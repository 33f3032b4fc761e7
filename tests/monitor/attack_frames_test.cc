// Attack: damaged camera frames (issue 14, safety item 1). A walk-in replay whose JPEG frames are
// cut to 30% (60%, 90%) of their bytes: the decoder used to warn and fill the rest with the last
// row, no fault was raised, and a person in the stop zone was CLEAR. Every damaged frame must be
// FAULT, the intact ones must not fault, and the status log has a line for every frame. Then the
// same cut frames through a lenient decoder (one that lets them through, as OpenCV does): the
// in-depth checks (repeated bottom rows, coverage per band) must still make each one FAULT.
//
// Rendered at 320x240 and 12 frames, so that the test stays quick under ASan.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "head_perception.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/runner.h"
#include "headloc/skin/skin_model.h"
#include "monitor_app.h"
#include "walk_replay.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

constexpr int kFrames = 12;
const cv::Point2d kHazardFloor(0.0, 2.0);  // world floor position of the hazard
// Frames cut short, and the share of their bytes they keep.
const std::map<int, double> kCut = {{1, 0.3}, {3, 0.6}, {5, 0.9}, {7, 0.3}, {9, 0.3}, {11, 0.3}};

struct CutReplay {
  fs::path dir;                    // replay folder with rig.yml
  fs::path config;                 // the cell
  std::vector<double> distance_m;  // true floor distance of the person to the hazard
  Rig rig;
  cv::Vec3d hazard_left;
};

std::vector<std::uint8_t> jpeg(const cv::Mat& img) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".jpg", img, bytes, {cv::IMWRITE_JPEG_QUALITY, 90});
  return bytes;
}

void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& bytes) {
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()),
             static_cast<std::streamsize>(bytes.size()));
}

// A person walks from 3.4 m to 0.4 m from the hazard; frames in kCut are cut (both cameras).
const CutReplay& cut_replay() {
  static const CutReplay made = [] {
    CutReplay c;
    c.dir = testing_scenes::fresh_temp_dir("headloc_attack", "frames");
    fs::create_directories(c.dir / "frames");
    const SyntheticSceneOptions o = testing_scenes::walk_camera();
    c.hazard_left = testing_scenes::head_centre_at(o, kHazardFloor);
    std::ofstream times(c.dir / "timestamps.csv");
    times << "frame,t_left_ns,t_right_ns\n";
    const auto distance = [](int i) { return 3.4 - 3.0 * i / (kFrames - 1); };
    const auto person_floor = [&](int i) { return cv::Point2d(0.0, kHazardFloor.y + distance(i)); };
    testing_walk::render_walk(o, {kFrames, person_floor, 200}, [&](int i, const SyntheticScene& s) {
      c.rig = s.rig;
      c.distance_m.push_back(distance(i));
      char name[16];
      std::snprintf(name, sizeof(name), "%04d", i);
      for (const auto& [side, img] : {std::pair{"_left", &s.left}, std::pair{"_right", &s.right}}) {
        std::vector<std::uint8_t> bytes = jpeg(*img);
        if (kCut.count(i))
          bytes.resize(static_cast<std::size_t>(static_cast<double>(bytes.size()) * kCut.at(i)));
        write_bytes(c.dir / "frames" / (std::string(name) + side + ".jpg"), bytes);
      }
      times << i << "," << 1000000000LL + i * 33333333LL << "," << 1000000000LL + i * 33333333LL
            << "\n";
    });
    write_rig(c.rig, c.dir / "rig.yml");
    c.config = c.dir / "cell.yml";
    std::ofstream(c.config) << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR
                            << "/models/skin_default.yml\n"
                            << "hazard: [" << c.hazard_left[0] << ", " << c.hazard_left[1] << ", "
                            << c.hazard_left[2]
                            << "]\nzones:\n"
                               "  - {name: approach, kind: warning, distance_m: 2.6}\n"
                               "  - {name: near, kind: slow, distance_m: 1.8}\n"
                               "  - {name: danger, kind: stop, distance_m: 1.6}\n"  // >= S (1.52 m)
                               "hold_time_s: 0\nrestart_interlock: false\n"
                               "faults: {max_processing_ms: 2000, frame_deadline_ms: 2000, "
                               "watchdog_ms: 5000}\n"
                               // its stop zone is partly out of view (coverage.h): warned only
                               "coverage: {warn_only: true}\n";
    return c;
  }();
  return made;
}

using testing_walk::read_status;
using testing_walk::StatusRow;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The program's path: replay folder, strict decoder, real pipeline, status and event logs.
TEST(AttackFrames, TruncatedJpegFramesOfAWalkInAreEachFault) {
  const CutReplay& c = cut_replay();
  MonitorAppOptions o;
  o.config = c.config;
  o.replay = c.dir;
  o.status_log = c.dir / "status.jsonl";
  o.events = c.dir / "events.jsonl";
  fs::remove(o.status_log);
  fs::remove(o.events);
  std::ostringstream out;
  ASSERT_EQ(run_monitor_app(o, out), 0) << out.str();
  const std::vector<StatusRow> rows = read_status(o.status_log);
  ASSERT_EQ(rows.size(), static_cast<std::size_t>(kFrames)) << out.str();  // a line per frame
  for (int i = 0; i < kFrames; ++i) {
    char name[16];
    std::snprintf(name, sizeof(name), "%04d", i);
    EXPECT_EQ(rows[i].frame, name);
    if (kCut.count(i)) {
      EXPECT_EQ(rows[i].state, "FAULT")
          << "frame " << i << " cut to " << kCut.at(i) << ", person at " << c.distance_m[i] << " m";
      EXPECT_NE(rows[i].faults.find("frame_corrupt"), std::string::npos) << rows[i].faults;
    } else {
      // The in-depth checks do not fire on the intact frames of the real pipeline.
      EXPECT_EQ(rows[i].faults.find("frame_corrupt"), std::string::npos) << i << rows[i].faults;
      EXPECT_EQ(rows[i].faults.find("disparity_collapsed"), std::string::npos)
          << i << rows[i].faults;
    }
  }
  // The event log says why, naming the file.
  const std::string events = read_text(o.events);
  EXPECT_NE(events.find("0001_left.jpg: cannot decode image: JPEG: Premature end of JPEG file"),
            std::string::npos)
      << events.substr(0, 2000);
}

// Decodes each frame leniently (cv::imdecode: a cut JPEG comes back whole, its missing part the
// last decoded row repeated) and never marks a pair as damaged: a decoder that slips.
class LenientReplay : public FrameSource {
 public:
  explicit LenientReplay(const fs::path& dir) : entries_(list_replay(dir)) {}
  FrameRead read(std::chrono::milliseconds) override {
    FrameRead r;
    if (next_ >= entries_.size()) {
      r.status = ReadStatus::kEnd;
      return r;
    }
    const ReplayEntry& e = entries_[next_];
    r.status = ReadStatus::kFrame;
    r.frame.left = cv::imread(e.left.string(), cv::IMREAD_COLOR);
    r.frame.right = cv::imread(e.right.string(), cv::IMREAD_COLOR);
    r.frame.name = e.name;
    r.frame.t_left_ns = r.frame.t_right_ns = steady_now_ns();
    r.frame.recording_time_s = static_cast<double>(next_) / 30.0;
    r.frame.sequence = next_++;
    return r;
  }
  SourceStats stats() const override { return {}; }
  std::string describe() const override { return "lenient replay"; }

 private:
  std::vector<ReplayEntry> entries_;
  std::size_t next_ = 0;
};

std::vector<MonitorStep> run_lenient(const FaultOptions& faults) {
  const CutReplay& c = cut_replay();
  MonitorConfig config = parse_monitor_config(read_text(c.config), c.config);
  config.faults.repeated_rows_share = faults.repeated_rows_share;
  config.faults.min_band_coverage = faults.min_band_coverage;
  Monitor monitor(config, c.rig, std::nullopt);
  HeadPerception perception(c.rig, read_skin_model(config.skin_model),
                            monitor_pipeline_options(config.heads));
  LenientReplay source(c.dir);
  std::vector<MonitorStep> steps;
  RunOptions ro;
  ro.lossless = true;
  ro.on_step = [&](const MonitorStep& s, const StereoFrame* f) {
    if (f) steps.push_back(s);
  };
  run_monitor(monitor, source, perception, MonitorOutputs{}, ro);
  return steps;
}

bool has_code(const MonitorStep& s, FaultCode code) {
  for (const Fault& f : s.faults)
    if (f.code == code) return true;
  return false;
}

TEST(AttackFrames, ALenientDecoderIsCaughtByTheRepeatedRowsAndTheCoverageBands) {
  const CutReplay& c = cut_replay();
  FaultOptions both;
  FaultOptions bands_only;
  bands_only.repeated_rows_share = 0;  // the second line of defence alone
  for (const FaultOptions& f : {both, bands_only}) {
    const std::vector<MonitorStep> steps = run_lenient(f);
    ASSERT_EQ(steps.size(), static_cast<std::size_t>(kFrames));
    for (int i = 0; i < kFrames; ++i) {
      if (!kCut.count(i)) {
        EXPECT_FALSE(has_code(steps[i], FaultCode::kFrameCorrupt)) << i;
        EXPECT_FALSE(has_code(steps[i], FaultCode::kDisparityCollapsed)) << i;
        continue;
      }
      // The band check alone sees a cut only once a whole band (1/8 of the height) is lost.
      if (f.repeated_rows_share == 0 && kCut.at(i) >= 0.9) continue;
      EXPECT_EQ(steps[i].state, SafetyState::kFault)
          << "frame " << i << " cut to " << kCut.at(i) << ", person at " << c.distance_m[i]
          << " m, repeated-rows check " << (f.repeated_rows_share > 0 ? "on" : "off");
      if (f.repeated_rows_share > 0) {
        EXPECT_TRUE(has_code(steps[i], FaultCode::kFrameCorrupt)) << i;
      }
      if (kCut.at(i) < 0.9) {
        EXPECT_TRUE(has_code(steps[i], FaultCode::kDisparityCollapsed)) << i;
      }
    }
  }
}

}  // namespace
}  // namespace headloc
