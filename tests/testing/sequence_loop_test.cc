// A family played in memory (sequence_loop.h, monitor-soak --family): the first loop is the
// renderer's own frames, later loops the same script under fresh sensor noise (never a repeat),
// the truth follows the cycle; the commissioned machine volumes come from the family's geometry.
#include "headloc/testing/sequence_loop.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <set>

#include <opencv2/core.hpp>

#include "headloc/core/error.h"
#include "headloc/testing/fast_noise.h"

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

std::vector<StereoFrame> play(SequenceLoopSource& src) {
  std::vector<StereoFrame> got;
  for (FrameRead f = src.read(std::chrono::milliseconds(0)); f.status == ReadStatus::kFrame;
       f = src.read(std::chrono::milliseconds(0)))
    got.push_back(f.frame);
  return got;
}

// Later loops' noise (fast_noise.h's generator) against the first loop's (the renderer's cv::RNG)
// on the same ideal views of a family without image effects: the residual's mean and standard
// deviation alike (sigma 1.5 rounded: ~1.53 levels), and uncorrelated with the first loop's. The
// frames not kept are dropped as they come: their buffers are reused, never those of a frame held.
TEST(SequenceLoop, LaterLoopsDrawTheRenderersNoiseModelAfreshInReusedBuffers) {
  SequenceLoopSource src(small("machine_parts"), 60, textures());
  std::map<int, StereoFrame> kept;  // positions 0, 12, 25 of both loops
  std::set<const std::uint8_t*> buffers;
  cv::Mat held_copy;
  for (int k = 0; k < 60; ++k) {
    const FrameRead f = src.read(std::chrono::milliseconds(0));
    ASSERT_EQ(f.status, ReadStatus::kFrame);
    if (k % 30 == 0 || k % 30 == 12 || k % 30 == 25) {
      kept[k] = f.frame;
      if (k == 30) held_copy = f.frame.left.clone();
    } else if (k > 30) {
      for (const auto& [n, held] : kept) {
        EXPECT_NE(f.frame.left.data, held.left.data) << k << " " << n;
        EXPECT_NE(f.frame.right.data, held.right.data) << k << " " << n;
      }
      buffers.insert(f.frame.left.data);
      buffers.insert(f.frame.right.data);
    }
  }
  EXPECT_TRUE(identical(kept.at(30).left, held_copy));  // nobody wrote into a frame held
  // 50 dropped later-loop views in three pairs of buffers: frames 42 and 55, kept, took the pair
  // the dropped frames before them had used, and the next dropped ones a new pair.
  EXPECT_EQ(buffers.size(), 6u);
  double n = 0, s1 = 0, s2 = 0, t1 = 0, t2 = 0, st = 0;
  for (int c : {0, 12, 25}) {
    ASSERT_TRUE(src.renderer().effects(c).is_identity());
    const cv::Mat ideal = src.renderer().render_noise_free(c).scene.left_noise_free;
    const cv::Mat& first = kept.at(c).left;
    const cv::Mat& later = kept.at(c + 30).left;
    for (int v = 0; v < ideal.rows; ++v) {
      for (int u = 0; u < ideal.cols; ++u) {
        for (int k = 0; k < 3; ++k) {
          const auto x = static_cast<double>(ideal.at<cv::Vec3f>(v, u)[k]);
          if (x < 8 || x > 247) continue;  // not saturated by the noise
          const double a = first.at<cv::Vec3b>(v, u)[k] - x, b = later.at<cv::Vec3b>(v, u)[k] - x;
          n += 1;
          s1 += a;
          s2 += a * a;
          t1 += b;
          t2 += b * b;
          st += a * b;
        }
      }
    }
  }
  ASSERT_GT(n, 100000);
  const double mean_first = s1 / n, mean_later = t1 / n;
  const double sd_first = std::sqrt(s2 / n - mean_first * mean_first);
  const double sd_later = std::sqrt(t2 / n - mean_later * mean_later);
  EXPECT_NEAR(sd_first, std::sqrt(1.5 * 1.5 + 1.0 / 12), 0.03);  // the check passes the renderer
  EXPECT_NEAR(sd_later, sd_first, 0.03);
  EXPECT_NEAR(mean_later, mean_first, 0.03);
  EXPECT_NEAR(mean_later, 0.0, 0.03);
  const double corr = (st / n - mean_first * mean_later) / (sd_first * sd_later);
  EXPECT_LT(std::abs(corr), 0.03);  // a fresh draw, not the first loop's again
}

// Every later-loop frame is fast_noise.h's draw of its own seed (noise_seed(k), left stream 0,
// right 1) on the kept ideal views, with the family's effects for its cycle position exactly as
// the renderer applies them (the lighting families' effects through RowToneMap).
TEST(SequenceLoop, LaterLoopsAreTheFastNoiseWithTheFamilysEffects) {
  // Flicker bands: a gain per row (the light step's and the drift's tables are checked against
  // apply_sensor_effects in sensor_effects_test, ARowToneMapGivesTheEffectsImagesByteForByte).
  for (const std::string family : {"flicker"}) {
    const SequenceOptions cycle = small(family);
    SequenceLoopSource src(cycle, 61, textures());
    const std::vector<StereoFrame> got = play(src);
    ASSERT_EQ(got.size(), 61u);
    const SequenceRenderer& r = src.renderer();
    for (int k : {30, 41, 52}) {
      const int c = k % 30;
      ASSERT_FALSE(r.effects(c).is_identity()) << family;
      const SequenceFrame ideal = r.render_noise_free(c);
      cv::Mat l16, r16, l, rt;
      ideal.scene.left_noise_free.convertTo(l16, CV_16UC3, 64.0);
      ideal.scene.right_noise_free.convertTo(r16, CV_16UC3, 64.0);
      add_fast_sensor_noise(l16, 64.0, r.noise_sigma(), r.noise_seed(k), 0, l);
      add_fast_sensor_noise(r16, 64.0, r.noise_sigma(), r.noise_seed(k), 1, rt);
      r.apply_effects(c, r.noise_seed(k), l, rt);
      EXPECT_TRUE(identical(got[static_cast<std::size_t>(k)].left, l)) << family << " " << k;
      EXPECT_TRUE(identical(got[static_cast<std::size_t>(k)].right, rt)) << family << " " << k;
    }
    EXPECT_FALSE(identical(got[30].left, got[60].left)) << family;
  }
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
