// `headloc-train-skin` and `headloc skin` as users run them: bad input gives a clear message
// naming the file and a non-zero exit (or a "skipping" line), outputs read back.
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "../common/command.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_model.h"
#include "test_util.h"

namespace headloc {
namespace {

using skin_test::random_bgr;
using skin_test::TempDir;
namespace fs = std::filesystem;

const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/";
const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/skin/";
const std::string kModel = std::string(HEADLOC_SOURCE_DIR) + "/models/skin_default.yml";

using RunResult = test::CommandResult;
RunResult run(const std::string& program, const std::string& args) {
  return test::run_shell(kBin + program + " " + args);
}

bool has(const RunResult& r, const std::string& text) {
  return r.output.find(text) != std::string::npos;
}

// A folder of photos with masks, one of them bad (mask of another size).
void make_set(const TempDir& dir) {
  fs::create_directories(dir / "img");
  fs::create_directories(dir / "gt");
  for (int i = 0; i < 8; ++i) {
    std::ostringstream name;
    name << "p" << i;
    cv::Mat img = random_bgr(30, 40, static_cast<uint64_t>(i));
    img(cv::Rect(5, 5, 15, 15)).setTo(cv::Scalar(120, 150, 210));
    cv::Mat mask(30, 40, CV_8UC1, cv::Scalar(0));
    mask(cv::Rect(5, 5, 15, 15)).setTo(255);
    save_image(dir / "img" / (name.str() + ".png"), img);
    save_image(dir / "gt" / (name.str() + ".png"), i == 3 ? mask(cv::Rect(0, 0, 20, 20)) : mask);
  }
}

TEST(SkinCli, TrainerSkipsOrStopsOnABadPairAndSaysWhich) {
  TempDir dir("cli_train");
  make_set(dir);
  const std::string base = "--images " + (dir / "img").string() + " --masks " +
                           (dir / "gt").string() + " --out " + (dir / "m.yml").string() + " -q";
  const RunResult skip = run("headloc-train-skin", base + " --plot " + (dir / "roc.png").string());
  EXPECT_EQ(skip.status, 0) << skip.output;
  EXPECT_TRUE(has(skip, "skipping " + (dir / "gt" / "p3.png").string() + ": mask is 20x20"))
      << skip.output;
  EXPECT_TRUE(has(skip, "evaluation on the test split")) << skip.output;
  EXPECT_TRUE(has(skip, "rule-based")) << skip.output;
  EXPECT_NO_THROW(read_skin_model(dir / "m.yml"));
  EXPECT_EQ(load_image(dir / "roc.png").cols, 640);
  fs::remove(dir / "m.yml");
  const RunResult stop = run("headloc-train-skin", base + " --on-bad-pair stop");
  EXPECT_EQ(stop.status, 1) << stop.output;
  EXPECT_TRUE(has(stop, "headloc-train-skin: error: " + (dir / "gt" / "p3.png").string()))
      << stop.output;
  EXPECT_TRUE(has(stop, "[stopping: on-bad-pair = stop]")) << stop.output;
  EXPECT_FALSE(fs::exists(dir / "m.yml"));
  const RunResult bad_option = run("headloc-train-skin", base + " --on-bad-pair maybe");
  EXPECT_EQ(bad_option.status, 1);
  EXPECT_TRUE(has(bad_option, "--on-bad-pair = maybe: expected skip or stop")) << bad_option.output;
  const RunResult bins = run("headloc-train-skin", base + " --bins 4x4");
  EXPECT_TRUE(has(bins, "--bins = '4x4'")) << bins.output;
}

TEST(SkinCli, SkinCommandWritesMaskAndOverlayAndScoresAgainstTruth) {
  TempDir dir("cli_skin");
  const std::string photo = kData + "pratheepan/FamilyPhoto/CDVP-group.jpg";
  const std::string truth = kData + "pratheepan/GroundT_FamilyPhoto/CDVP-group.png";
  const RunResult r = run("headloc", "skin --model " + kModel + " --image " + photo + " --out " +
                                         (dir / "mask.png").string() + " --overlay " +
                                         (dir / "o.png").string() + " --truth " + truth);
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_TRUE(has(r, "F1 ")) << r.output;
  const cv::Mat mask = load_image(dir / "mask.png");
  const cv::Mat img = load_image(photo);
  EXPECT_EQ(mask.size(), img.size());
  EXPECT_EQ(mask.type(), CV_8UC1);
  EXPECT_EQ(cv::countNonZero((mask != 0) & (mask != 255)), 0);
  EXPECT_GT(cv::countNonZero(mask), 0);
  EXPECT_EQ(load_image(dir / "o.png").size(), img.size());
  const RunResult rule =
      run("headloc", "skin --rule --image " + photo + " --out " + (dir / "rule.png").string());
  EXPECT_EQ(rule.status, 0) << rule.output;
}

TEST(SkinCli, SkinCommandRefusesNewerAndCorruptModels) {
  TempDir dir("cli_models");
  std::ifstream in(kModel);
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  text.replace(text.find("version: 2"), 10, "version: 9");
  std::ofstream(dir / "newer.yml") << text;
  const std::string photo = kData + "ecu-sample/images/im00001.jpg";
  const RunResult newer =
      run("headloc", "skin --model " + (dir / "newer.yml").string() + " --image " + photo +
                         " --out " + (dir / "m.png").string());
  EXPECT_EQ(newer.status, 1);
  EXPECT_TRUE(has(newer, (dir / "newer.yml").string() + ": skin model format version 9 is newer"))
      << newer.output;
  std::ofstream(dir / "junk.yml") << "{{{ not yaml";
  const RunResult junk =
      run("headloc", "skin --model " + (dir / "junk.yml").string() + " --image " + photo +
                         " --out " + (dir / "m.png").string());
  EXPECT_EQ(junk.status, 1);
  EXPECT_TRUE(has(junk, (dir / "junk.yml").string())) << junk.output;
  EXPECT_FALSE(fs::exists(dir / "m.png"));
  const RunResult none =
      run("headloc", "skin --image " + photo + " --out " + (dir / "m.png").string());
  EXPECT_EQ(none.status, 1);
  EXPECT_TRUE(has(none, "exactly one of --model MODEL or --rule")) << none.output;
}

}  // namespace
}  // namespace headloc
