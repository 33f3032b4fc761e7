// A family played in memory (sequence_loop.h, monitor-soak --family): the first loop is the
// renderer's own frames, later loops the same script under fresh sensor noise (never a repeat),
// the truth follows the cycle; the commissioned machine volumes come from the family's geometry.
#include "headloc/testing/sequence_loop.h"

#include <gtest/gtest.h>

#include <filesystem>

#include <opencv2/core.hpp>

#include "headloc/core/error.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

const SyntheticTextures& textures() {
  static const SyntheticTextures t =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data" / "faces");
  return t;
}

SequenceOptions small(const std::string& family, double seconds = 1.0) {
  SequenceOptions o;
  o.family = family;
  o.seconds = seconds;
  o.image_size = {160, 120};
  return o;
}

bool identical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

double mean_abs_diff(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat d;
  cv::absdiff(a, b, d);
  const cv::Scalar m = cv::mean(d);
  return (m[0] + m[1] + m[2]) / 3;
}

TEST(SequenceLoop, FinishingTheNoiseFreeViewsGivesTheRenderedFrame) {
  const SequenceRenderer r(small("flicker"), textures());
  for (int i : {0, 13}) {
    const SequenceFrame full = r.render(i);
    const SequenceFrame ideal = r.render_noise_free(i);
    ASSERT_EQ(ideal.scene.left_noise_free.type(), CV_32FC3);
    cv::Mat l, rt;
    r.finish_frame(ideal.scene.left_noise_free, ideal.scene.right_noise_free, i, r.noise_seed(i), l,
                   rt);
    EXPECT_TRUE(identical(l, full.left)) << i;
    EXPECT_TRUE(identical(rt, full.right)) << i;
    EXPECT_EQ(ideal.distances_m, full.distances_m);
    // Another seed: the same frame under another noise draw.
    r.finish_frame(ideal.scene.left_noise_free, ideal.scene.right_noise_free, i,
                   r.noise_seed(i + 1000), l, rt);
    EXPECT_FALSE(identical(l, full.left));
    EXPECT_LT(mean_abs_diff(l, full.left), 3.0);  // noise of sigma 1.5 twice, not another scene
  }
}

TEST(SequenceLoop, LaterLoopsRepeatTheScriptWithFreshNoise) {
  const SequenceOptions cycle = small("lights_step");  // 30 frames: the step at 10, back at 20
  SequenceLoopSource src(cycle, 65, textures());
  const SequenceRenderer r(cycle, textures());
  ASSERT_EQ(src.cycle_frames(), 30);
  std::vector<StereoFrame> got;
  for (;;) {
    FrameRead f = src.read(std::chrono::milliseconds(0));
    if (f.status == ReadStatus::kEnd) break;
    ASSERT_EQ(f.status, ReadStatus::kFrame);
    EXPECT_EQ(f.frame.name, std::to_string(got.size()));
    EXPECT_EQ(f.frame.sequence, got.size());
    ASSERT_TRUE(f.frame.recording_time_s);
    EXPECT_NEAR(*f.frame.recording_time_s, 0.033333333 * static_cast<double>(got.size()), 1e-9);
    got.push_back(f.frame);
  }
  ASSERT_EQ(got.size(), 65u);
  EXPECT_EQ(src.stats().delivered, 65u);
  EXPECT_EQ(src.read(std::chrono::milliseconds(0)).status, ReadStatus::kEnd);
  // The first loop is the renderer's own sequence.
  for (int i : {0, 15, 29}) {
    const SequenceFrame f = r.render(i);
    EXPECT_TRUE(identical(got[static_cast<std::size_t>(i)].left, f.left)) << i;
    EXPECT_TRUE(identical(got[static_cast<std::size_t>(i)].right, f.right)) << i;
  }
  // Frames 30 and 60 are cycle position 0 again: the same scene and lighting, other noise.
  for (std::size_t k : {30u, 60u}) {
    EXPECT_FALSE(identical(got[k].left, got[0].left)) << k;
    EXPECT_FALSE(identical(got[k].right, got[0].right)) << k;
    EXPECT_LT(mean_abs_diff(got[k].left, got[0].left), 3.0) << k;
    EXPECT_GT(mean_abs_diff(got[k].left, got[0].left), 0.5) << k;  // a whole noise draw
  }
  EXPECT_FALSE(identical(got[30].left, got[60].left));
  // Position 15 is lit +40%: its repeat at 45 is as bright, not like the unlit frame 0.
  const double lit = cv::mean(got[15].left)[1], again = cv::mean(got[45].left)[1];
  EXPECT_NEAR(again, lit, 0.5);
  EXPECT_GT(lit, cv::mean(got[0].left)[1] + 10);
  // The truth of every frame, the cycle's repeated.
  ASSERT_EQ(src.truth().size(), 65u);
  for (std::size_t k = 0; k < 65; ++k) {
    EXPECT_EQ(src.truth()[k].number, static_cast<long>(k));
    ASSERT_TRUE(src.truth()[k].nearest_m);
    EXPECT_EQ(*src.truth()[k].nearest_m, *src.truth()[k % 30].nearest_m);
    EXPECT_FALSE(src.truth()[k].fault);
  }
  EXPECT_NEAR(*src.truth()[0].nearest_m, *r.render(0).distances_m.at(0), 1e-12);
}

TEST(SequenceLoop, RefusesNoFramesAndTheEmptyCell) {
  EXPECT_THROW(SequenceLoopSource(small("flicker"), 0, textures()), OptionError);
  SequenceOptions empty = small("flicker");
  empty.empty = true;
  EXPECT_THROW(SequenceLoopSource(empty, 10, textures()), OptionError);
}

TEST(SequenceLoop, MachinePartsRepeatEveryTwelveSeconds) {
  EXPECT_EQ(family_cycle_seconds("machine_parts", 10), 12.0);
  EXPECT_EQ(family_cycle_seconds("flicker", 10), 10.0);
  EXPECT_THROW(family_cycle_seconds("juggling", 10), OptionError);
  // Frame 360 of a 24 s render (the second cycle) shows what frame 0 shows.
  const SequenceRenderer r(small("machine_parts", 24.0), textures());
  const SequenceFrame a = r.render_noise_free(0), b = r.render_noise_free(360),
                      c = r.render_noise_free(60);
  EXPECT_LT(cv::norm(a.scene.left_noise_free, b.scene.left_noise_free, cv::NORM_INF), 1e-3);
  EXPECT_GT(cv::norm(a.scene.left_noise_free, c.scene.left_noise_free, cv::NORM_INF), 10);
}

TEST(SequenceLoop, TheMachineVolumeIsThePartsSweepPlusTheMargin) {
  const std::vector<FamilyMachineVolume> v = family_machine_volumes("machine_parts", 0.15);
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].name, "part");
  // x = 0.5 sin() +- 0.175 m, y = 0.3 +- 0.175 m, 1.3 m high; plus 0.15 m.
  EXPECT_NEAR(v[0].x_m[0], -0.825, 1e-12);
  EXPECT_NEAR(v[0].x_m[1], 0.825, 1e-12);
  EXPECT_NEAR(v[0].y_m[0], -0.025, 1e-12);
  EXPECT_NEAR(v[0].y_m[1], 0.625, 1e-12);
  EXPECT_NEAR(v[0].height_m[0], 0.0, 1e-12);
  EXPECT_NEAR(v[0].height_m[1], 1.45, 1e-12);
  EXPECT_NEAR(family_machine_volumes("machine_parts", 0.0)[0].x_m[1], 0.675, 1e-12);
  EXPECT_TRUE(family_machine_volumes("lights_step").empty());
  EXPECT_TRUE(family_commissioning_yaml("walkin").empty());
  EXPECT_THROW(family_machine_volumes("machine_parts", -0.1), OptionError);
  const std::string y = family_commissioning_yaml("machine_parts");
  EXPECT_NE(y.find("restart_interlock: true\n"), std::string::npos) << y;
  EXPECT_NE(y.find("  - {name: part, box: {x: [-0.825, 0.825], y: [-0.025, 0.625]}, height_m: "
                   "[0, 1.45]}\n"),
            std::string::npos)
      << y;
  EXPECT_EQ(commissioning_reset_frames(0.3), (std::vector<std::uint64_t>{0, 10}));
  EXPECT_EQ(commissioning_reset_frames(0.5), (std::vector<std::uint64_t>{0, 16}));
  EXPECT_EQ(commissioning_reset_frames(0.0), (std::vector<std::uint64_t>{0, 1}));
  EXPECT_THROW(commissioning_reset_frames(-1), OptionError);
}

}  // namespace
}  // namespace headloc
