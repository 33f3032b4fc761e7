// The moved-camera check (rig_check.h) on rendered cells (lib/testing): a static cell, then the
// right camera bumped by 0.5, 1 or 2 degrees about one axis, must raise rig_moved within 30 frames
// (1 s at 30 fps); the same cell with nothing moved, a person walking through, or the light stepped
// by +-40% must never raise it. The bump is what a camera rotated about its centre sees: the
// rendered right image warped by H = K R K^-1. Disparity comes from the real SAD engine
// (lib/stereo), so a bump degrades it as it would live.
//
// Thresholds (RigCheckOptions defaults) were chosen on the cells of seeds 1 and 2; the assertions
// run on kReportSeeds (11-13), which played no part in choosing them. The tests take one report
// seed each, to keep the suite short; bench/monitor rig_check_eval (build/bin/rig-check-eval)
// runs every report seed, every axis and angle, the cost beside StereoBM and the tuning evidence.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <vector>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/monitor/monitor.h"
#include "headloc/monitor/rig_check.h"
#include "headloc/testing/static_cell.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

constexpr double kFps = 30;
constexpr int kStaticFrames = 45;  // the no-bump sequences are twice this long
constexpr int kBeforeBump = 15;    // static frames before a bump
constexpr int kMaxLatency = 30;    // frames: 1 s at 30 fps
constexpr std::uint64_t kReportSeeds[] = {11, 12, 13};

const SyntheticTextures& textures() {
  static const SyntheticTextures t =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
  return t;
}

using Frame = StaticCellFrame;

struct Cell : StaticCell {
  explicit Cell(std::uint64_t seed) : StaticCell(seed, textures()) {}
};

SyntheticSceneOptions cell_options(std::uint64_t seed, int people) {
  return static_cell_options(seed, people, textures());
}

// Frames of a static sequence: first_raised is the 1-based frame that first raised rig_moved
// (0: never), times the rig check's cost per frame.
struct Sequence {
  int first_raised = 0;
  std::vector<double> times_ms;
  std::vector<RigCheckResult> evidence;
};

void feed(RigCheck& check, const Frame& f, const BackgroundModel& bg, int n, Sequence& run) {
  const std::optional<Fault> fault = check.update(f.left, f.right, f.disparity, &bg);
  run.times_ms.push_back(check.last().time_ms);
  run.evidence.push_back(check.last());
  if (fault && run.first_raised == 0) {
    EXPECT_EQ(fault->code, FaultCode::kRigMoved);
    run.first_raised = n;
  }
}

std::string axis_name(int axis) { return axis == 0 ? "pitch" : axis == 1 ? "yaw" : "roll"; }

// Static frames, then bumped frames until rig_moved (at most kMaxLatency + 10).
Sequence bump_run(Cell& cell, int axis, double angle_deg) {
  RigCheck check(cell.rig());
  Sequence before;
  for (int i = 0; i < kBeforeBump; ++i)
    feed(check, cell.frame(i), cell.background(), i + 1, before);
  EXPECT_EQ(before.first_raised, 0) << "seed " << cell.seed() << ": raised before the bump";
  Sequence after;
  for (int i = 0; i < kMaxLatency + 10 && after.first_raised == 0; ++i)
    feed(check, cell.frame(kBeforeBump + i, 1.0, axis, angle_deg), cell.background(), i + 1, after);
  return after;
}

TEST(RigCheck, BumpOfHalfToTwoDegreesAboutAnyAxisRaisesRigMovedWithinOneSecond) {
  for (const std::uint64_t seed : {kReportSeeds[0]}) {
    Cell cell(seed);
    for (int axis = 0; axis < 3; ++axis)
      for (const double angle : {0.5, 2.0}) {
        const Sequence run = bump_run(cell, axis, angle);
        std::cout << "seed " << seed << " " << axis_name(axis) << " " << angle
                  << " deg: rig_moved after " << run.first_raised << " frames; last evidence "
                  << run.evidence.back() << "\n";
        EXPECT_GT(run.first_raised, 0) << "seed " << seed << " " << axis_name(axis) << " " << angle;
        EXPECT_LE(run.first_raised, kMaxLatency) << "seed " << seed << " " << axis_name(axis);
      }
  }
}

// Normal scenes: nothing moved, the light stepped up or down by 40% (both cameras), a slow exposure
// drift, and a person walking across the cell in front of the boxes.
TEST(RigCheck, NoRigMovedInStaticLightStepAndWalkingSequences) {
  int frames = 0;
  for (const std::uint64_t seed : {kReportSeeds[1]}) {
    Cell cell(seed);
    for (const char* family : {"static", "light +40%", "light -40%", "exposure drift"}) {
      RigCheck check(cell.rig());
      Sequence run;
      for (int i = 0; i < 2 * kStaticFrames; ++i) {
        const std::string f = family;
        double gain = 1.0;
        if (f == "light +40%" && i >= kStaticFrames / 2) gain = 1.4;
        if (f == "light -40%" && i >= kStaticFrames / 2) gain = 0.6;
        if (f == "exposure drift") gain = 1.0 - 0.4 * i / (2.0 * kStaticFrames);
        feed(check, cell.frame(i, gain), cell.background(), i + 1, run);
        ++frames;
      }
      EXPECT_EQ(run.first_raised, 0)
          << "seed " << seed << " " << family << ": " << run.evidence[run.first_raised - 1];
    }
    // A person walking from the left wall to the right one, 2 m in front of the camera's foot.
    RigCheck check(cell.rig());
    Sequence run;
    SyntheticSceneOptions o = cell_options(seed, 0);
    constexpr int kWalkFrames = 24;  // 0.8 s: rendering dominates the test's time
    for (int i = 0; i < kWalkFrames; ++i) {
      SyntheticPerson p;
      p.floor_xy_m = {-1.6 + 3.2 * i / (kWalkFrames - 1.0), 2.5};
      p.yaw_rad = 1.2;
      o.people = {p};
      const SyntheticScene s = render_scene(o, textures());
      feed(check, cell.make(s.left, s.right, i, 1.0, 0, 0), cell.background(), i + 1, run);
      ++frames;
    }
    EXPECT_EQ(run.first_raised, 0)
        << "seed " << seed << " walking: " << run.evidence[std::max(0, run.first_raised - 1)];
  }
  std::cout << "no-bump frames checked: " << frames << "\n";
}

// Through the Monitor: the fault is in the step, commands FAULT, and is bit 16 of the registers.
TEST(RigCheck, MonitorStepCarriesRigMovedAndGoesToFault) {
  Cell cell(kReportSeeds[0]);
  MonitorConfig config;
  config.hazard_left = {0, 1.5, 3};
  config.zones = {{"danger", ZoneKind::kStop, 0.5}};
  config.faults.max_processing_ms = 10000;
  config.faults.frozen_frames = 0;
  config.state_machine.restart_interlock = false;
  Monitor monitor(config, cell.rig(), cell.background());
  std::int64_t now_ns = 1'000'000'000;
  int raised_at = 0;
  for (int i = 0; i < kStaticFrames + kMaxLatency; ++i) {
    const bool bumped = i >= kStaticFrames;
    const Frame f = cell.frame(i, 1.0, 1, bumped ? 1.0 : 0.0);
    StereoFrame frame;
    frame.name = std::to_string(i);
    frame.left = f.left;
    frame.right = f.right;
    frame.t_left_ns = frame.t_right_ns = now_ns;
    PerceptionResult p;
    p.disparity = f.disparity;
    const MonitorStep step = monitor.step(frame, &p, "", now_ns, i / kFps);
    now_ns += static_cast<std::int64_t>(1e9 / kFps);
    const bool moved = (fault_bits(step.faults) & static_cast<std::uint32_t>(FaultCode::kRigMoved));
    if (!bumped) {
      EXPECT_FALSE(moved) << "frame " << i << ": " << step.rig_check;
      continue;
    }
    if (moved && raised_at == 0) raised_at = i - kStaticFrames + 1;
    if (moved) {
      EXPECT_EQ(step.state, SafetyState::kFault);
    }
  }
  EXPECT_GT(raised_at, 0);
  EXPECT_LE(raised_at, kMaxLatency);
  EXPECT_EQ(static_cast<std::uint32_t>(FaultCode::kRigMoved), 1u << 16);
  EXPECT_EQ(to_string(FaultCode::kRigMoved), "rig_moved");
}

// Persistence: one bumped frame among static ones does not raise; once raised, the fault stays
// through clean frames until clear_frames of them in a row.
TEST(RigCheck, OneBadFrameDoesNotRaiseAndARaisedFaultHoldsUntilAClearRun) {
  Cell cell(kReportSeeds[1]);
  RigCheckOptions o;
  o.clear_frames = 20;
  o.feature_every = 1;  // so that the one bumped frame is looked at
  RigCheck check(cell.rig(), o);
  const BackgroundModel& bg = cell.background();
  for (int i = 0; i < 30; ++i) {
    const Frame f = cell.frame(i, 1.0, 0, i == 15 ? 2.0 : 0.0);
    EXPECT_FALSE(check.update(f.left, f.right, f.disparity, &bg)) << "frame " << i;
  }
  int i = 30;
  for (; i < 60 && !check.raised(); ++i) {
    const Frame f = cell.frame(i, 1.0, 0, 2.0);
    check.update(f.left, f.right, f.disparity, &bg);
  }
  ASSERT_TRUE(check.raised());
  // Camera restored: still raised for clear_frames - 1 clean frames, cleared at the last.
  for (int k = 1; k <= o.clear_frames; ++k) {
    const Frame f = cell.frame(i + k);
    const bool active = check.update(f.left, f.right, f.disparity, &bg).has_value();
    if (k < o.clear_frames)
      EXPECT_TRUE(active) << "clean frame " << k;
    else
      EXPECT_FALSE(active);
  }
}

TEST(RigCheck, FeatureEvidenceMeasuresTheVerticalOffsetOfAPitch) {
  Cell cell(kReportSeeds[2]);
  const double f_px = cell.rig().focal_px();
  // Both descriptors: the upright BRIEF (the default) and ORB's rotated one (the reference).
  for (const bool upright : {true, false}) {
    RigCheckOptions o;
    o.upright_descriptors = upright;
    RigCheck check(cell.rig(), o);
    for (const double angle : {0.0, 1.0}) {
      const Frame fr = cell.frame(7, 1.0, 0, angle);
      RigCheckResult r;
      check.feature_evidence(fr.left, fr.right, nullptr, r);
      ASSERT_TRUE(r.vertical_px) << "upright " << upright << ": " << r;
      EXPECT_GE(r.inliers, 100) << "upright " << upright << ": " << r;
      // dy = -f w_x at the principal point (rig_check.h), within a third of a pixel.
      EXPECT_NEAR(std::abs(r.dy_offset_px), f_px * std::tan(angle * CV_PI / 180), 0.35)
          << "upright " << upright << ": " << r;
    }
  }
}

cv::Mat grey_of(const cv::Mat& image) {
  cv::Mat grey;
  cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  return grey;
}

// fast_corners keeps the corners ORB (one level, FAST_SCORE) keeps: the same positions and scores.
TEST(RigCheck, FastCornersAreOrbsCorners) {
  Cell cell(kReportSeeds[0]);
  const cv::Mat grey = grey_of(cell.frame(3).left);
  for (const int threshold : {20, 40}) {
    for (const int n : {100, 400}) {
      const cv::Ptr<cv::ORB> orb =
          cv::ORB::create(n, 1.2f, 1, rig_detail::kEdge, 0, 2, cv::ORB::FAST_SCORE, 31, threshold);
      std::vector<cv::KeyPoint> expected, got;
      orb->detect(grey, expected);
      rig_detail::fast_corners(grey, n, threshold, got);
      ASSERT_GE(expected.size(), static_cast<std::size_t>(n) / 2);
      const auto key = [](const std::vector<cv::KeyPoint>& k) {
        std::vector<std::array<float, 3>> v;
        v.reserve(k.size());
        for (const cv::KeyPoint& p : k) v.push_back({p.pt.y, p.pt.x, p.response});
        std::sort(v.begin(), v.end());
        return v;
      };
      EXPECT_EQ(key(got), key(expected)) << "threshold " << threshold << ", " << n << " corners";
    }
  }
}

// The descriptor kernel against its plain reference, bit for bit, on every corner of a frame; the
// pattern stays in the patch and each bit splits the corners.
TEST(RigCheck, UprightDescriptorsMatchTheReference) {
  const auto& pattern = rig_detail::upright_pattern();
  for (const auto& p : pattern) {
    for (const std::int8_t c : p) EXPECT_LE(std::abs(static_cast<int>(c)), 15);
    EXPECT_FALSE(p[0] == p[2] && p[1] == p[3]);
  }
  Cell cell(kReportSeeds[1]);
  for (const int frame : {0, 5}) {
    const cv::Mat grey = grey_of(cell.frame(frame, 1.0, 2, 1.0).right);
    std::vector<cv::KeyPoint> keypoints;
    rig_detail::fast_corners(grey, 400, 20, keypoints);
    ASSERT_GE(keypoints.size(), 200U);
    cv::Mat blurred, got, expected;
    rig_detail::descriptor_blur(grey, blurred);
    // The interior is the whole image's Gaussian blur (to a grey level of rounding), the margin 0.
    cv::Mat whole;
    cv::GaussianBlur(grey, whole, cv::Size(7, 7), 2, 2, cv::BORDER_REFLECT_101);
    const int m = rig_detail::kBlurMargin;
    const cv::Rect inside(m, m, grey.cols - 2 * m, grey.rows - 2 * m);
    EXPECT_LE(cv::norm(blurred(inside), whole(inside), cv::NORM_INF), 1) << "frame " << frame;
    EXPECT_EQ(cv::sum(blurred)[0], cv::sum(blurred(inside))[0]) << "frame " << frame;
    EXPECT_GT(cv::sum(blurred(inside))[0], 0) << "frame " << frame;
    // A view with a row step wider than its width: the kernel's offsets follow the step.
    cv::Mat padded(blurred.rows, blurred.cols + 24, CV_8U, cv::Scalar(0));
    blurred.copyTo(padded(cv::Rect(0, 0, blurred.cols, blurred.rows)));
    const cv::Mat view = padded(cv::Rect(0, 0, blurred.cols, blurred.rows));
    rig_detail::upright_descriptors(view, keypoints, got);
    rig_detail::upright_descriptors_reference(blurred, keypoints, expected);
    ASSERT_EQ(got.size(), expected.size());
    EXPECT_EQ(cv::norm(got, expected, cv::NORM_HAMMING), 0) << "frame " << frame;
    // Each bit is set on some corners and clear on others (a bit of two equal points is not).
    int constant_bits = 0;
    for (int bit = 0; bit < rig_detail::kPairs; ++bit) {
      int set = 0;
      for (int j = 0; j < got.rows; ++j) set += (got.at<std::uint8_t>(j, bit / 8) >> (bit % 8)) & 1;
      constant_bits += set == 0 || set == got.rows;
    }
    EXPECT_LE(constant_bits, 2) << "frame " << frame;
  }
  // A corner whose patch leaves the image is refused.
  cv::Mat small(40, 40, CV_8U, cv::Scalar(0)), d;
  EXPECT_THROW(rig_detail::upright_descriptors(small, {cv::KeyPoint(5.f, 20.f, 31.f)}, d), Error);
}

// Starting FAST at a higher threshold finds the same corners: every result of the feature check
// equals the reference's (fast_threshold only), bit for bit, on a static cell, a light step down
// to 30% (too few corners at the higher start: detected again) and bumps.
TEST(RigCheck, AdaptiveFastThresholdGivesTheSameEvidence) {
  Cell cell(kReportSeeds[1]);
  RigCheckOptions o;
  o.feature_every = 1;
  RigCheckOptions reference_options = o;
  reference_options.adaptive_fast = false;
  RigCheck adaptive(cell.rig(), o), reference(cell.rig(), reference_options);
  int retries = 0, started_higher = 0;
  for (int i = 0; i < 12; ++i) {
    const double gain = i == 6 ? 0.3 : 1.0;
    const int axis = i < 8 ? 0 : i % 3;
    const double angle = i < 8 ? 0.0 : 1.5;
    const Frame f = cell.frame(i, gain, axis, angle);
    for (const int start : adaptive.fast_start()) started_higher += start > o.fast_threshold;
    adaptive.update(f.left, f.right, f.disparity, &cell.background());
    reference.update(f.left, f.right, f.disparity, &cell.background());
    const RigCheckResult& a = adaptive.last();
    const RigCheckResult& b = reference.last();
    retries += a.fast_retries;
    EXPECT_EQ(b.fast_retries, 0);
    EXPECT_EQ(a.matches, b.matches) << "frame " << i;
    EXPECT_EQ(a.inliers, b.inliers) << "frame " << i;
    EXPECT_EQ(a.vertical_px, b.vertical_px) << "frame " << i;
    EXPECT_EQ(a.dy_offset_px, b.dy_offset_px) << "frame " << i;
    EXPECT_EQ(a.dy_slope, b.dy_slope) << "frame " << i;
    EXPECT_EQ(a.median_abs_dy_px, b.median_abs_dy_px) << "frame " << i;
    EXPECT_EQ(a.feature_compared, b.feature_compared) << "frame " << i;
    EXPECT_EQ(a.feature_offset_px, b.feature_offset_px) << "frame " << i;
    EXPECT_EQ(a.feature_support, b.feature_support) << "frame " << i;
    EXPECT_EQ(a.suspect, b.suspect) << "frame " << i;
    EXPECT_EQ(a.raised, b.raised) << "frame " << i;
  }
  EXPECT_GT(started_higher, 10);  // the higher start was used
  EXPECT_GT(retries, 0);          // and the fallback too (the dark frame)
}

TEST(RigCheck, OptionsNameTheBadField) {
  RigCheckOptions o;
  o.raise_k = 11;
  try {
    o.validate();
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("rig_check.raise_k"), std::string::npos) << e.what();
  }
  o = {};
  o.raise_n = 31;
  EXPECT_THROW(o.validate(), Error);
  o = {};
  o.offset_window_px = 0.5;
  EXPECT_THROW(o.validate(), Error);
}

// Issue 12 item 4: the presence model compares geometry (disparity), so a light step of +-40% on
// both cameras or a slow exposure drift neither fills the empty cell nor hides a person standing
// in it. Checked on every frame of each family, on two of the report seeds.
TEST(Presence, ALightStepOrExposureDriftNeitherFillsNorEmptiesTheCell) {
  constexpr int kFrames = 12;
  for (const std::uint64_t seed : {kReportSeeds[0], kReportSeeds[2]}) {
    Cell cell(seed);
    const Rig& rig = cell.rig();
    ASSERT_TRUE(rig.floor_plane);
    const cv::Vec3d hazard(0, 1, 3);
    const PresenceOptions po;
    // Where the steady cell sees the person well (boxes of the random cell may hide one spot):
    // the first of a few places with a blob of at least twice the limit at gain 1.
    SyntheticScene with_person;
    bool placed = false;
    for (const cv::Point2d xy : {cv::Point2d(0.3, 3.0), cv::Point2d(-0.8, 2.5),
                                 cv::Point2d(1.0, 2.5), cv::Point2d(0.0, 2.0)}) {
      SyntheticSceneOptions o = cell_options(seed, 0);
      SyntheticPerson person;
      person.floor_xy_m = xy;
      o.people = {person};
      with_person = render_scene(o, textures());
      const Frame f = cell.make(with_person.left, with_person.right, 599, 1.0, 0, 0);
      const ForegroundResult r =
          find_foreground(f.disparity, cell.background(), rig.Q, *rig.floor_plane, hazard, po);
      if (!r.blobs.empty() && r.blobs[0].volume_m3 >= 2 * po.min_volume_m3) {
        placed = true;
        break;
      }
    }
    ASSERT_TRUE(placed) << "seed " << seed << ": no place where the steady cell sees a person";
    for (const char* family : {"light +40%", "light -40%", "exposure drift"}) {
      const std::string f = family;
      double min_person = 1e9, max_empty = 0;
      for (int i = 0; i < kFrames; ++i) {
        const double gain = f == "light +40%"   ? 1.4
                            : f == "light -40%" ? 0.6
                                                : 1.0 - 0.4 * i / kFrames;
        const Frame empty = cell.frame(500 + i, gain);
        const ForegroundResult fe = find_foreground(empty.disparity, cell.background(), rig.Q,
                                                    *rig.floor_plane, hazard, po);
        const double empty_volume = fe.blobs.empty() ? 0.0 : fe.blobs[0].volume_m3;
        EXPECT_LT(empty_volume, po.min_volume_m3)
            << "seed " << seed << " " << family << " frame " << i;
        const Frame full = cell.make(with_person.left, with_person.right, 600 + i, gain, 0, 0);
        const ForegroundResult fp =
            find_foreground(full.disparity, cell.background(), rig.Q, *rig.floor_plane, hazard, po);
        const double person_volume = fp.blobs.empty() ? 0.0 : fp.blobs[0].volume_m3;
        EXPECT_GE(person_volume, po.min_volume_m3) << "seed " << seed << " " << family << " " << i;
        min_person = std::min(min_person, person_volume);
        max_empty = std::max(max_empty, empty_volume);
      }
      std::cout << "seed " << seed << " " << family << ": empty cell largest blob "
                << fixed(max_empty, 3) << " m^3, person smallest blob " << fixed(min_person, 3)
                << " m^3 (limit " << po.min_volume_m3 << ")\n";
    }
  }
}

// A re-learning asked while rig_moved is active is refused (a background learned through the
// moved camera would hide the move); one asked on an intact rig learns the cell as it is now: a
// cabinet put in after the first learning stops being a person-sized foreground volume.
TEST(Relearn, LearnsTheCellAsItIsNowAndIsRefusedWhileRigMoved) {
  Cell cell(kReportSeeds[1]);
  SyntheticSceneOptions o = cell_options(kReportSeeds[1], 0);
  SyntheticBox cabinet;
  cabinet.floor_xy_m = {0.2, 3.0};
  cabinet.size_m = {0.5, 0.5, 1.4};
  o.boxes.push_back(cabinet);
  const SyntheticScene changed = render_scene(o, textures());
  MonitorConfig config;
  config.hazard_left = {0, 1.5, 3};
  config.zones = {{"danger", ZoneKind::kStop, 3.0}};
  config.faults.max_processing_ms = 10000;
  config.faults.frozen_frames = 0;
  config.state_machine.restart_interlock = false;
  config.state_machine.hold_time_s = 0;
  Monitor monitor(config, cell.rig(), cell.background());
  std::int64_t now_ns = 1'000'000'000;
  int frame_no = 0;
  auto step = [&](const Frame& f) {
    StereoFrame frame;
    frame.name = std::to_string(frame_no);
    frame.left = f.left;
    frame.right = f.right;
    frame.t_left_ns = frame.t_right_ns = now_ns;
    PerceptionResult p;
    p.disparity = f.disparity;
    MonitorStep s = monitor.step(frame, &p, "", now_ns, frame_no / kFps);
    now_ns += static_cast<std::int64_t>(1e9 / kFps);
    ++frame_no;
    return s;
  };
  const auto has = [](const MonitorStep& s, FaultCode c) {
    return (fault_bits(s.faults) & static_cast<std::uint32_t>(c)) != 0;
  };
  MonitorStep s;
  for (int i = 0; i < 5; ++i) s = step(cell.make(changed.left, changed.right, i, 1.0, 0, 0));
  EXPECT_EQ(s.state, SafetyState::kStop) << "the new cabinet is a foreground volume in the zone";
  monitor.request_relearn("test");
  s = step(cell.make(changed.left, changed.right, 10, 1.0, 0, 0));
  ASSERT_TRUE(s.relearn);
  EXPECT_EQ(s.relearn->status, "started");
  EXPECT_EQ(s.state, SafetyState::kFault);
  EXPECT_TRUE(has(s, FaultCode::kBackgroundRelearn));
  for (int i = 0; i < 60 && !s.learned_background; ++i) {
    s = step(cell.make(changed.left, changed.right, 11 + i, 1.0, 0, 0));
    if (!s.learned_background) {
      EXPECT_EQ(s.state, SafetyState::kFault);
    }
  }
  ASSERT_TRUE(s.learned_background);
  EXPECT_EQ(s.relearn->status, "finished");
  for (int i = 0; i < 3; ++i) s = step(cell.make(changed.left, changed.right, 80 + i, 1.0, 0, 0));
  EXPECT_EQ(s.state, SafetyState::kClear) << s.zone_reason;
  // Bump the right camera until rig_moved, then ask again: refused, no re-learning.
  for (int i = 0; i < kMaxLatency && !has(s, FaultCode::kRigMoved); ++i)
    s = step(cell.make(changed.left, changed.right, 100 + i, 1.0, 0, 1.0));
  ASSERT_TRUE(has(s, FaultCode::kRigMoved));
  monitor.request_relearn("test");
  s = step(cell.make(changed.left, changed.right, 140, 1.0, 0, 1.0));
  ASSERT_TRUE(s.relearn);
  EXPECT_EQ(s.relearn->status, "refused");
  EXPECT_FALSE(monitor.relearning());
  EXPECT_FALSE(has(s, FaultCode::kBackgroundRelearn));
}

}  // namespace
}  // namespace headloc
