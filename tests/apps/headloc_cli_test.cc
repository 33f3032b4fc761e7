// `headloc rectify | disparity | eval-disparity` as users run them: every bad input a clear
// message and a non-zero exit, every output file readable.
#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "../common/command.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/core/rig.h"
#include "headloc/stereo/disparity.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/headloc";
const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/";

using test::CommandResult;
CommandResult run(const std::string& args) { return test::run_shell(kBin + " " + args); }

class HeadlocCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("headloc_cli_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

const std::string kPair = "--left " + kData + "cones/im2.png --right " + kData + "cones/im6.png";

TEST_F(HeadlocCli, DisparityWritesEveryOutputAndScores) {
  const CommandResult r =
      run("disparity " + kPair + " --max-disparity 64 --block 9 --out " + path("d.pfm") +
          " --color " + path("d.png") + " --valid " + path("v.png") + " --measured " +
          path("m.pfm") + " --confidence " + path("c.pfm") + " --confident " + path("k.png") +
          " --gt " + kData + "cones/disp2.png --gt-scale 4 --repeat 3");
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("time per run (ms): min"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("dense:    bad1"), std::string::npos) << r.output;
  const cv::Mat d = read_pfm(path("d.pfm"));
  EXPECT_EQ(d.size(), cv::Size(450, 375));
  EXPECT_EQ(cv::countNonZero(d == kInvalidDisparity), 0);  // dense
  const cv::Mat m = read_pfm(path("m.pfm"));
  const cv::Mat valid = load_image(path("v.png"));
  EXPECT_EQ(cv::countNonZero(valid), cv::countNonZero(m != kInvalidDisparity));
  const cv::Mat color = load_image(path("d.png"));
  EXPECT_EQ(color.type(), CV_8UC3);
  // Invalid pixels are black in the picture of the measured map: none in the dense one.
  EXPECT_GT(cv::countNonZero(valid == 0), 0);
  // The confident mask is the measured pixels whose confidence reaches the default threshold.
  const cv::Mat confidence = read_pfm(path("c.pfm"));
  const cv::Mat confident = load_image(path("k.png"), ImageMode::kGray);
  EXPECT_EQ(cv::countNonZero((confidence != 0) & (valid == 0)), 0);
  EXPECT_EQ(cv::countNonZero(confident != ((confidence >= kDefaultConfidenceThreshold) & valid)),
            0);
  EXPECT_GT(cv::countNonZero(confident), cv::countNonZero(valid) / 2);
  EXPECT_LT(cv::countNonZero(confident), cv::countNonZero(valid));
  EXPECT_NE(r.output.find("confident: bad1"), std::string::npos) << r.output;
}

// The sparsification report on a one-scene folder: tables, the chosen threshold and the plot.
TEST_F(HeadlocCli, EvalDisparitySparsificationWritesTablesAndPlot) {
  const fs::path data = path("mb");
  fs::create_directories(data);
  {
    std::ifstream in(kData + "scenes.csv");
    std::ofstream out(data / "scenes.csv");
    std::string line;
    std::getline(in, line);
    out << line << "\n";
    while (std::getline(in, line))
      if (line.rfind("tsukuba,", 0) == 0) out << line << "\n";
  }
  fs::create_directory_symlink(fs::absolute(kData + "tsukuba"), data / "tsukuba");
  const CommandResult r = run("eval-disparity --runs 1 --data " + data.string() +
                              " --train tsukuba --plot " + path("s.png"));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("confidence threshold chosen on tsukuba"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("| tsukuba | train | 91."), std::string::npos) << r.output;
  const cv::Mat plot = load_image(path("s.png"));
  EXPECT_EQ(plot.size(), cv::Size(3 * 420, 300 + 40));
  const CommandResult bad =
      run("eval-disparity --runs 1 --data " + data.string() + " --train nosuch --sparsification");
  EXPECT_NE(bad.status, 0);
  EXPECT_NE(bad.output.find("scene 'nosuch' is not in"), std::string::npos) << bad.output;
}

TEST_F(HeadlocCli, RawPairWithRigAndPointCloud) {
  // A rectified rig of the scene's size makes the raw path run end to end; the PLY reads back.
  write_rig(make_rectified_rig({450, 375}, 450.0, {225, 187.5}, 0.16), path("rig.yml"));
  const CommandResult r =
      run("disparity " + kPair + " --rig " + path("rig.yml") + " --max-disparity 64 --out " +
          path("d.pfm") + " --cloud " + path("c.ply"));
  ASSERT_EQ(r.status, 0) << r.output;
  std::ifstream ply(path("c.ply"), std::ios::binary);
  std::string line;
  size_t vertices = 0;
  while (std::getline(ply, line) && line != "end_header")
    if (line.rfind("element vertex ", 0) == 0) vertices = std::stoul(line.substr(15));
  const cv::Mat d = read_pfm(path("d.pfm"));
  EXPECT_EQ(vertices, static_cast<size_t>(cv::countNonZero(d > 0)));  // d = 0 is at infinity
  EXPECT_GT(vertices, 450u * 375u * 9 / 10);
  std::vector<char> body((std::istreambuf_iterator<char>(ply)), std::istreambuf_iterator<char>());
  ASSERT_EQ(body.size(), vertices * 15);  // 3 floats + 3 bytes
  float z;
  std::memcpy(&z, body.data() + 8, 4);
  EXPECT_GT(z, 0.5f);  // f B / d for d < 64: > 450 * 0.16 / 64 = 1.1 m
}

TEST_F(HeadlocCli, RectifyWritesBothImages) {
  write_rig(make_rectified_rig({450, 375}, 450.0, {225, 187.5}, 0.16), path("rig.yml"));
  const CommandResult r = run("rectify --rig " + path("rig.yml") + " " + kPair + " --out-left " +
                              path("l.png") + " --out-right " + path("r.png"));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(load_image(path("l.png")).size(), cv::Size(450, 375));
  EXPECT_EQ(load_image(path("r.png")).size(), cv::Size(450, 375));
}

TEST_F(HeadlocCli, BadInputIsAClearErrorAndNoOutput) {
  const std::string out = " --out " + path("d.pfm");
  struct Case {
    std::string args, message;
  };
  // A grey copy of the left image and a half-size copy, to mix types and sizes.
  save_image(path("grey.png"), load_image(kData + "cones/im2.png", ImageMode::kGray));
  cv::Mat small;
  cv::resize(load_image(kData + "cones/im6.png"), small, {225, 187});
  save_image(path("small.png"), small);
  std::ofstream(path("junk.png")) << "junk";
  write_rig(make_rectified_rig({640, 480}, 500.0, {320, 240}, 0.1), path("rig640.yml"));
  std::ofstream(path("trunc.pfm")) << "Pf\n450 375\n-1\nabc";
  const Case cases[] = {
      {"disparity --left " + kData + "cones/im2.png --right " + path("small.png") +
           " --max-disparity 64" + out,
       "left is 450x375 BGR, right is 225x187 BGR"},
      {"disparity --left " + kData + "cones/im2.png --right " + path("grey.png") +
           " --max-disparity 64" + out,
       "both must be grey or both colour"},
      {"disparity --left " + path("junk.png") + " --right " + path("grey.png") +
           " --max-disparity 64" + out,
       "junk.png: cannot decode image"},
      {"disparity --left " + path("none.png") + " --right " + path("grey.png") +
           " --max-disparity 64" + out,
       "none.png: no such image file"},
      {"disparity " + kPair + " --max-disparity 0" + out, "max_disparity = 0"},
      {"disparity " + kPair + " --max-disparity -5" + out, "max_disparity = -5"},
      {"disparity " + kPair + " --max-disparity 500" + out,
       "expected less than the image width 450"},
      {"disparity " + kPair + " --max-disparity 64 --block 8" + out, "block = 8"},
      {"disparity " + kPair + " --max-disparity 64 --block 31" + out, "block = 31"},
      {"disparity " + kPair + " --max-disparity 64 --presmooth 0.1" + out, "presmooth_sigma"},
      {"disparity " + kPair + " --max-disparity 64 --presmooth 4" + out, "presmooth_sigma"},
      {"disparity " + kPair + " --max-disparity 64 --rig " + path("rig640.yml") + out,
       "the rig is for 640x480 images, --left"},
      {"disparity " + kPair + " --max-disparity 64 --gt " + path("trunc.pfm") + out,
       "truncated PFM"},
      {"disparity " + kPair + " --max-disparity 64 --cloud " + path("c.ply") + out,
       "--cloud needs --rig"},
      {"disparity " + kPair + out, "max-disparity"},
      {"disparity " + kPair + " --max-disparity 64 --bogus 1" + out,
       "unrecognised option '--bogus'"},
      {"rectify --rig " + path("none.yml") + " " + kPair + " --out-left a.png --out-right b.png",
       "none.yml: no such rig file"},
  };
  for (const Case& c : cases) {
    const CommandResult r = run(c.args);
    EXPECT_NE(r.status, 0) << c.args;
    EXPECT_NE(r.output.find(c.message), std::string::npos) << c.args << "\n" << r.output;
    EXPECT_EQ(r.output.find("unexpected error"), std::string::npos) << r.output;
  }
  EXPECT_FALSE(fs::exists(path("d.pfm")));  // nothing half-written by a failed run
}

TEST_F(HeadlocCli, HelpAndUnknownCommands) {
  const CommandResult help = run("disparity --help");
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.output.find("--max-disparity"), std::string::npos);
  const CommandResult top = run("--help");
  EXPECT_EQ(top.status, 0);
  EXPECT_NE(top.output.find("disparity"), std::string::npos);
  const CommandResult unknown = run("frobnicate");
  EXPECT_EQ(unknown.status, 1);  // docs/architecture.md "Exit status": bad input
  EXPECT_NE(unknown.output.find("unknown command 'frobnicate'"), std::string::npos);
}

}  // namespace
}  // namespace headloc
