#include "headloc/testing/sequence_families.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/testing/sequence_eval.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

const SyntheticTextures& textures() {
  static const SyntheticTextures t =
      load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data" / "faces");
  return t;
}

const HeadLibrary& heads() {
  static const HeadLibrary h = load_head_library(fs::path(HEADLOC_SOURCE_DIR) / "data" / "heads");
  return h;
}

SequenceOptions small(const std::string& family, double seconds = 1.0) {
  SequenceOptions o;
  o.family = family;
  o.seconds = seconds;
  o.image_size = {160, 120};
  return o;
}

TEST(SequenceFamilies, NamesAreUniqueAndUnknownOnesAreListed) {
  std::set<std::string> names;
  for (const SequenceFamily& f : sequence_families()) {
    EXPECT_TRUE(names.insert(f.name).second) << f.name;
    EXPECT_FALSE(f.what.empty());
  }
  EXPECT_GE(names.size(), 14u);
  try {
    sequence_family("juggling");
    ADD_FAILURE();
  } catch (const OptionError& e) {
    EXPECT_NE(std::string(e.what()).find("walkin"), std::string::npos) << e.what();
  }
  SequenceOptions o = small("walkin");
  o.seconds = 0.5;
  EXPECT_THROW(o.validate(), OptionError);
}

TEST(SequenceFamilies, TheWalkInComesCloseAndGoesBack) {
  const SequenceRenderer r(small("walkin", 2.0), textures());
  ASSERT_EQ(r.frames(), 60);
  const auto d = [&](int i) { return *r.render(i).distances_m.at(0); };
  EXPECT_GT(d(0), 3.0);
  EXPECT_LT(d(30), 0.6);
  EXPECT_GT(d(59), 3.0);
  EXPECT_FALSE(r.render(30).fault);
}

TEST(SequenceFamilies, TheEmptyCellHasNobodyAndNoEffects) {
  SequenceOptions o = small("lens_covered", 1.5);
  o.empty = true;
  const SequenceRenderer r(o, textures());
  const SequenceFrame f = r.render(r.frames() - 1);
  EXPECT_TRUE(f.distances_m.empty());
  EXPECT_FALSE(f.fault);
}

TEST(SequenceFamilies, ACoveredLensIsDarkAndDemandsFault) {
  const SequenceRenderer r(small("lens_covered", 1.5), textures());
  const SequenceFrame before = r.render(0), after = r.render(r.frames() - 1);
  EXPECT_FALSE(before.fault);
  EXPECT_TRUE(after.fault);
  cv::Mat g0, g1;
  cv::cvtColor(before.left, g0, cv::COLOR_BGR2GRAY);
  cv::cvtColor(after.left, g1, cv::COLOR_BGR2GRAY);
  EXPECT_LT(cv::mean(g1)[0], 0.8 * cv::mean(g0)[0]);
}

TEST(SequenceFamilies, ABumpMovesTheRightImageAndFaultIsDueOneSecondLater) {
  const SequenceRenderer r(small("bumped", 3.0), textures());
  const int onset = r.frames() / 3;
  const SequenceFrame ideal = r.render(onset - 1), bumped = r.render(onset);
  // Same scene before and after the bump (a standing person): the right view changes, the left
  // does not beyond noise.
  const double dl = cv::norm(ideal.left, bumped.left, cv::NORM_L1) / ideal.left.total();
  const double dr = cv::norm(ideal.right, bumped.right, cv::NORM_L1) / ideal.right.total();
  EXPECT_GT(dr, 2 * dl);
  EXPECT_FALSE(bumped.fault);
  EXPECT_TRUE(r.render(onset + 30).fault);
}

TEST(SequenceFamilies, AWrittenSequenceReadsBackAsTruth) {
  const fs::path dir = fs::temp_directory_path() / ("headloc_fam_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  write_sequence(small("crossing", 1.0), textures(), dir);
  const std::vector<TruthFrame> t = read_sequence_truth(dir);
  ASSERT_EQ(t.size(), 30u);
  ASSERT_TRUE(t[15].nearest_m.has_value());
  EXPECT_NEAR(*t[15].nearest_m, 1.2, 0.35);  // the nearer of the two crossing people
  std::ifstream csv(dir / "truth.csv");
  std::string header, row;
  std::getline(csv, header);
  std::getline(csv, row);
  EXPECT_EQ(header, "frame,person,distance_m,fault,feet_m,pose");
  EXPECT_NE(row.find(",walking"), std::string::npos) << row;
  EXPECT_TRUE(fs::exists(dir / "rig.yml"));
  fs::remove_all(dir);
}

// The truth is the nearest body part: never farther than the feet, and 0.1-0.3 m nearer for a
// walking adult; bending over the table towards the hazard brings the body much nearer.
TEST(SequenceFamilies, TheTruthIsTheNearestBodyPart) {
  const SequenceRenderer r(small("reach_table", 3.0), textures());
  for (int i : {0, 20, 60, 89}) {
    const SequenceFrame f = r.render(i);
    ASSERT_EQ(f.distances_m.size(), 1u);
    EXPECT_LE(*f.distances_m[0], *f.feet_m[0] - 0.05) << i;
  }
  const SequenceFrame walking = r.render(10), bending = r.render(55);
  EXPECT_EQ(walking.poses[0], SyntheticPose::kWalking);
  EXPECT_GT(*walking.distances_m[0], *walking.feet_m[0] - 0.35);
  EXPECT_EQ(bending.poses[0], SyntheticPose::kBending);
  EXPECT_LT(*bending.distances_m[0], *bending.feet_m[0] - 0.35);
}

TEST(SequenceFamilies, PosesFollowTheFamily) {
  for (std::uint64_t seed : {1u, 2u}) {
    SequenceOptions o = small("crouch", 2.0);
    o.seed = seed;
    const SequenceRenderer r(o, textures());
    EXPECT_EQ(r.render(0).poses[0], SyntheticPose::kWalking);
    EXPECT_EQ(r.render(30).poses[0],
              seed == 1 ? SyntheticPose::kCrouching : SyntheticPose::kKneeling);
  }
  const SequenceRenderer carry(small("carry_box"), textures());
  EXPECT_EQ(carry.render(5).poses[0], SyntheticPose::kCarrying);
  EXPECT_EQ(carry.render(5).scene.heads.size(), 1u);
}

// With the head library the people wear mesh heads (ICT FaceKit mixes), seed by seed the same.
TEST(SequenceFamilies, MeshHeadsAreDeterministic) {
  SequenceOptions o = small("walkin", 1.0);
  o.image_size = {320, 240};
  const SequenceRenderer a(o, textures(), &heads()), b(o, textures(), &heads());
  const SequenceFrame fa = a.render(10), fb = b.render(10);
  EXPECT_EQ(cv::norm(fa.left, fb.left, cv::NORM_INF), 0.0);
  ASSERT_EQ(fa.scene.heads.size(), 1u);
  EXPECT_GT(fa.scene.heads[0].visible_pixels, 20);
  const SequenceRenderer ellipsoid(o, textures());
  EXPECT_GT(cv::norm(fa.left, ellipsoid.render(10).left, cv::NORM_L1), 0.0);
  o.seed = 2;
  const SequenceRenderer c(o, textures(), &heads());
  EXPECT_GT(cv::norm(fa.left, c.render(10).left, cv::NORM_L1), 0.0);
}

}  // namespace
}  // namespace headloc
