// The moved-camera check (lib/monitor rig_check.h) evaluated on rendered static cells
// (lib/testing static_cell.h), beyond what the unit tests (tests/monitor/rig_check_test.cc) have
// time for:
//  - latency: the right camera bumped by 0.5, 1 and 2 degrees about each axis, on every report
//    seed (11-13), frames from the bump to rig_moved (limit: 30 = 1 s at 30 fps);
//  - false raises: static, light +-40% and exposure-drift sequences and a person walking through
//    the cell, on every report seed;
//  - cost: the feature evidence and the background evidence per frame beside OpenCV's StereoBM
//    (64 disparities, block 9) on the same pair, medians of 21, at 320x240 and 640x480;
//  - --tune: the evidence itself on the tuning seeds (1, 2), which chose RigCheckOptions' defaults.
// It prints a table and exits 1 when a bump is missed or late or a static frame raised.
//   build/bin/rig-check-eval [--tune] [--seeds "11 12 13"]
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/format.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/rig_check.h"
#include "headloc/testing/static_cell.h"
#include "headloc/testing/synthetic_scene.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

constexpr int kStaticFrames = 90;
constexpr int kBeforeBump = 15;
constexpr int kMaxLatency = 30;
constexpr int kWalkFrames = 40;

std::string axis_name(int axis) { return axis == 0 ? "pitch" : axis == 1 ? "yaw" : "roll"; }

// Frames first.. first + count - 1 fed until rig_moved is raised (gain(i) of frame i); 0 = never.
int feed_until_raised(RigCheck& check, StaticCell& cell, int first, int count,
                      const std::function<double(int)>& gain, int axis, double angle) {
  for (int i = 0; i < count; ++i) {
    const StaticCellFrame f = cell.frame(first + i, gain(i), axis, angle);
    if (check.update(f.left, f.right, f.disparity, &cell.background())) return i + 1;
  }
  return 0;
}

int latency(std::uint64_t seed, const SyntheticTextures& textures, bool& ok) {
  StaticCell cell(seed, textures);
  int worst = 0;
  for (int axis = 0; axis < 3; ++axis)
    for (const double angle : {0.5, 1.0, 2.0}) {
      RigCheck check(cell.rig());
      const auto one = [](int) { return 1.0; };
      const int early = feed_until_raised(check, cell, 0, kBeforeBump, one, 0, 0);
      const int n = feed_until_raised(check, cell, kBeforeBump, kMaxLatency + 10, one, axis, angle);
      const bool good = early == 0 && n > 0 && n <= kMaxLatency;
      ok = ok && good;
      worst = std::max(worst, n == 0 ? 999 : n);
      std::cout << "seed " << seed << "  " << axis_name(axis) << " " << fixed(angle, 1)
                << " deg: rig_moved after " << (n == 0 ? std::string("never") : std::to_string(n))
                << " frames" << (early ? " (raised BEFORE the bump)" : "") << (good ? "" : "  FAIL")
                << "\n";
    }
  return worst;
}

int false_raises(std::uint64_t seed, const SyntheticTextures& textures, int& frames) {
  StaticCell cell(seed, textures);
  int raised = 0;
  // The light steps come after half the frames; the drift goes from gain 1 to 0.6.
  const std::pair<const char*, std::function<double(int)>> families[] = {
      {"static", [](int) { return 1.0; }},
      {"light +40%", [](int i) { return i < kStaticFrames / 2 ? 1.0 : 1.4; }},
      {"light -40%", [](int i) { return i < kStaticFrames / 2 ? 1.0 : 0.6; }},
      {"exposure drift", [](int i) { return 1.0 - 0.4 * i / kStaticFrames; }}};
  for (const auto& [name, gain] : families) {
    RigCheck check(cell.rig());
    const int n = feed_until_raised(check, cell, 0, kStaticFrames, gain, 0, 0);
    frames += n ? n : kStaticFrames;
    if (n) ++raised;
    std::cout << "seed " << seed << "  " << name << ": " << (n ? "RAISED" : "not raised") << "\n";
  }
  RigCheck check(cell.rig());
  SyntheticSceneOptions o = static_cell_options(seed, 0, textures);
  int n = 0;
  for (int i = 0; i < kWalkFrames && n == 0; ++i) {
    SyntheticPerson p;
    p.floor_xy_m = {-1.6 + 3.2 * i / (kWalkFrames - 1.0), 2.5};
    p.yaw_rad = 1.2;
    o.people = {p};
    const SyntheticScene s = render_scene(o, textures);
    const StaticCellFrame f = cell.make(s.left, s.right, i, 1.0, 0, 0);
    if (check.update(f.left, f.right, f.disparity, &cell.background())) n = i + 1;
    ++frames;
  }
  if (n) ++raised;
  std::cout << "seed " << seed << "  walking: " << (n ? "RAISED" : "not raised") << "\n";
  return raised;
}

void cost(std::uint64_t seed, const SyntheticTextures& textures) {
  constexpr int kRepeats = 21;
  for (const int scale : {1, 2}) {
    StaticCell cell(seed, textures, scale);
    const StaticCellFrame f = cell.frame(3);
    RigCheckOptions every;
    every.feature_every = 1;
    RigCheck check(cell.rig(), every);
    cv::Mat gl, gr, bm_out;
    cv::cvtColor(f.left, gl, cv::COLOR_BGR2GRAY);
    cv::cvtColor(f.right, gr, cv::COLOR_BGR2GRAY);
    const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(64, 9);
    std::vector<double> features, background, bm_ms;
    for (int i = 0; i < kRepeats; ++i) {
      RigCheckResult r;
      Stopwatch w;
      check.feature_evidence(f.left, f.right, &cell.background(), r);
      features.push_back(w.elapsed_ms());
      w = Stopwatch();
      check.background_evidence(f.disparity, cell.background(), r);
      background.push_back(w.elapsed_ms());
      w = Stopwatch();
      bm->compute(gl, gr, bm_out);
      bm_ms.push_back(w.elapsed_ms());
    }
    const double bm_median = median(bm_ms);
    const double per_frame = median(features) / RigCheckOptions{}.feature_every;
    std::cout << f.left.cols << "x" << f.left.rows << ": features " << fixed(median(features), 2)
              << " ms (" << fixed(median(features) / bm_median, 2) << "x StereoBM; every "
              << RigCheckOptions{}.feature_every << " frames: " << fixed(per_frame / bm_median, 2)
              << "x per frame), background " << fixed(median(background), 3) << " ms ("
              << fixed(median(background) / bm_median, 3) << "x), StereoBM " << fixed(bm_median, 2)
              << " ms (medians of " << kRepeats << ")\n";
  }
}

void tune(const SyntheticTextures& textures) {
  for (const std::uint64_t seed : {1, 2}) {
    StaticCell cell(seed, textures);
    RigCheck check(cell.rig());
    double max_v = 0, max_o = 0, max_f = 0;
    for (int i = 0; i < 60; ++i) {
      const double gain = i < 20 ? 1.0 : i < 40 ? 1.4 : 0.6;
      const StaticCellFrame f = cell.frame(i, gain);
      RigCheckResult r;
      check.feature_evidence(f.left, f.right, &cell.background(), r);
      check.background_evidence(f.disparity, cell.background(), r);
      max_v = std::max(max_v, r.vertical_px.value_or(0));
      max_o = std::max(max_o, std::abs(r.offset_px.value_or(0)));
      max_f = std::max(max_f, std::abs(r.feature_offset_px.value_or(0)));
    }
    std::cout << "seed " << seed << " no bump: max vertical " << max_v << " px, max offset "
              << max_o << " px, max feature offset " << max_f << " px\n";
    for (int axis = 0; axis < 3; ++axis)
      for (const double angle : {0.25, 0.5, 1.0, 2.0}) {
        const StaticCellFrame f = cell.frame(77, 1.0, axis, angle);
        RigCheckResult r;
        check.feature_evidence(f.left, f.right, &cell.background(), r);
        check.background_evidence(f.disparity, cell.background(), r);
        std::cout << "seed " << seed << " " << axis_name(axis) << " " << angle << ": " << r << "\n";
      }
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::uint64_t> seeds = {11, 12, 13};
  bool tuning = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--tune") {
      tuning = true;
    } else if (a == "--seeds" && i + 1 < argc) {
      std::istringstream in(argv[++i]);
      seeds.clear();
      for (std::uint64_t s = 0; in >> s;) seeds.push_back(s);
    } else if (a == "-h" || a == "--help") {
      std::cout << "usage: rig-check-eval [--tune] [--seeds \"11 12 13\"]\n"
                   "The moved-camera check on rendered cells: latency after bumps of 0.5-2 deg\n"
                   "about each axis, false raises in static/light/drift/walking sequences, cost\n"
                   "beside StereoBM. --tune prints the evidence on the tuning seeds 1 and 2.\n"
                   "Exit status: 0 all within limits, 1 a bump missed or late or a false raise,\n"
                   "2 bad usage.\n";
      return 0;
    } else {
      std::cerr << "rig-check-eval: unknown option '" << a << "' (see --help)\n";
      return 2;
    }
  }
  const SyntheticTextures textures =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  if (tuning) {
    tune(textures);
    return 0;
  }
  bool ok = true;
  int worst = 0, raised = 0, frames = 0;
  for (const std::uint64_t seed : seeds) worst = std::max(worst, latency(seed, textures, ok));
  for (const std::uint64_t seed : seeds) raised += false_raises(seed, textures, frames);
  cost(seeds.front(), textures);
  std::cout << "bumps: worst latency " << worst << " frames (limit " << kMaxLatency
            << "); no-bump sequences: " << raised << " raised in " << frames << " frames\n";
  return ok && raised == 0 ? 0 : 1;
}
