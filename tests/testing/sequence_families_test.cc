#include "headloc/testing/sequence_families.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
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
  EXPECT_TRUE(fs::exists(dir / "rig.yml"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace headloc
