// headloc-calibrate on bad input: a clear message, a non-zero exit, and nothing written.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "headloc/calib/marker.h"
#include "headloc/core/rig.h"

namespace {

namespace fs = std::filesystem;

const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/calib/";

struct CliRun {
  int exit_code = 0;
  std::string out, err;
};

class CalibrateCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::path(HEADLOC_BINARY_DIR) /
          ("calib_cli_" +
           std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir);
    fs::create_directories(dir / "out");
  }
  CliRun run(const std::string& args) const {
    const std::string cmd = std::string(HEADLOC_CALIBRATE_BIN) + " " + args + " >" +
                            (dir / "stdout.txt").string() + " 2>" + (dir / "stderr.txt").string();
    const int status = std::system(cmd.c_str());
    CliRun r;
    r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    r.out = slurp(dir / "stdout.txt");
    r.err = slurp(dir / "stderr.txt");
    return r;
  }
  static std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  std::string outputs() const {
    return " --out " + (dir / "out/rig.yml").string() + " --report " +
           (dir / "out/report.json").string() + " --preview " + (dir / "out/preview.png").string();
  }
  bool nothing_written() const { return fs::is_empty(dir / "out"); }
  void expect_failure(const std::string& args, const std::string& message) const {
    const CliRun r = run(args + outputs());
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.err.find("headloc-calibrate: error: "), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << "expected '" << message << "' in\n"
                                                      << r.err;
    EXPECT_TRUE(nothing_written()) << args;
  }
  fs::path dir;
};

TEST_F(CalibrateCli, NoFileMatchesTheGlob) {
  expect_failure("--left '" + kData + "nothing/left*.jpg' --right '" + kData +
                     "opencv-samples/right*.jpg' --board 9x6 --square 0.025",
                 "--left '" + kData + "nothing/left*.jpg' matches no file");
}

TEST_F(CalibrateCli, LeftAndRightCountsDiffer) {
  expect_failure("--left '" + kData + "opencv-samples/left0*.jpg' --right '" + kData +
                     "opencv-samples/right*.jpg' --board 9x6 --square 0.025",
                 "the left glob matches 9 files and the right glob 13");
}

TEST_F(CalibrateCli, ImageSizesDiffer) {
  fs::create_directories(dir / "in");
  fs::copy_file(kData + "opencv-samples/left01.jpg", dir / "in/left1.jpg");
  fs::copy_file(kData + "opencv-samples/right01.jpg", dir / "in/right1.jpg");
  fs::copy_file(kData + "sourishg-set1/left2.jpg", dir / "in/left2.jpg");
  fs::copy_file(kData + "sourishg-set1/right2.jpg", dir / "in/right2.jpg");
  expect_failure("--left '" + (dir / "in/left*.jpg").string() + "' --right '" +
                     (dir / "in/right*.jpg").string() + "' --board 9x6 --square 0.025",
                 "image sizes differ: " + (dir / "in/left2.jpg").string() + " is 640x360");
}

TEST_F(CalibrateCli, BoardNeverFoundPointsAtTheBoardSize) {
  // A board size that does not match the images: the board is never found.
  expect_failure("--left '" + kData + "sourishg-set1/left1[0-2].jpg' --right '" + kData +
                     "sourishg-set1/right1[0-2].jpg' --board 10x7 --square 0.025",
                 "the 10x7 board was found in both images of 0 of 3 pairs (left 0, right 0); at "
                 "least 3 are needed: check --board");
}

TEST_F(CalibrateCli, FewerThanThreeUsableViews) {
  expect_failure("--left '" + kData + "opencv-samples/left0[12].jpg' --right '" + kData +
                     "opencv-samples/right0[12].jpg' --board 9x6 --square 0.025",
                 "found in both images of 2 of 2 pairs (left 2, right 2); at least 3 are needed");
}

TEST_F(CalibrateCli, MalformedOptions) {
  expect_failure("--left a --right b --board 9-6 --square 0.025",
                 "board = 9-6: expected COLSxROWS");
  expect_failure("--left a --right b --board 9x6 --square -1", "board.square_m = -1");
  expect_failure("--left a --right b --board 9x6 --square 0.02 --rectification x",
                 "rectification = x: expected fusiello or opencv");
  const CliRun r =
      run("--left a --right b --board 9x6 --square 0.02 --out /nonexistent/dir/rig.yml");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("out = /nonexistent/dir/rig.yml"), std::string::npos) << r.err;
}

TEST_F(CalibrateCli, BoardOptionsAreRequiredOnce) {
  expect_failure("--left a --right b --square 0.025", "--board COLSxROWS is required");
  expect_failure("--left a --right b --board 9x6", "--square METRES is required");
  expect_failure("--left a --right b --board 9x6 --square 0.02 --board-file x.yml",
                 "give either --board-file or --board and --square");
}

TEST_F(CalibrateCli, MissingCameraDevice) {
  expect_failure(
      "--left-device /dev/video-headloc-missing-0 --right-device "
      "/dev/video-headloc-missing-1 --board 9x6 --square 0.025 --headless",
      "--left-device /dev/video-headloc-missing-0: no such device");
}

TEST_F(CalibrateCli, CalibratesAndPrintsRmsAndPerViewErrors) {
  const CliRun r = run("-q --left '" + kData + "opencv-samples/left0[1-6].jpg' --right '" + kData +
                       "opencv-samples/right0[1-6].jpg' --board-file " + HEADLOC_SOURCE_DIR +
                       "/calib/boards/opencv-samples-9x6-25mm.yml" + outputs() + " --ros-dir " +
                       (dir / "out").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.rfind("stereo rms ", 0), 0u) << r.out;
  EXPECT_NE(r.out.find("\n6 "), std::string::npos) << r.out;  // the row of view 6
  for (const char* f : {"rig.yml", "report.json", "preview.png", "left.yaml", "right.yaml"})
    EXPECT_TRUE(fs::exists(dir / "out" / f)) << f;
  EXPECT_TRUE(r.err.empty()) << r.err;  // -q
}

}  // namespace

// Floor mode (--rig --floor-left --floor-right, docs/commissioning.md) on bad input.
class CalibrateFloorCli : public CalibrateCli {};

TEST_F(CalibrateFloorCli, MissingPiecesAndMixedModesAreNamed) {
  const std::string rig = std::string(HEADLOC_SOURCE_DIR) + "/calib/opencv-samples-rig.yml";
  const std::string img = kData + "sourishg-set1/left1.jpg";
  CliRun r = run("--floor-left " + img + " --floor-right " + img + " --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--rig RIG is required with --floor-left"), std::string::npos) << r.err;
  r = run("--rig " + rig + " --floor-left " + img + " --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--floor-left and --floor-right are both required"), std::string::npos)
      << r.err;
  r = run("--rig " + rig + " --floor-left " + img + " --floor-right " + img +
          " --left 'x*.png' --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("floor mode"), std::string::npos) << r.err;
  r = run("--rig " + rig + " --floor-left " + img + " --floor-right " + img +
          " --board 9x6 --square 0.1 --board-thickness 0.5");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("board_thickness_m"), std::string::npos) << r.err;
  // The floor from live cameras: the pair or the devices, not both; a missing device is named.
  r = run("--rig " + rig + " --floor-left " + img + " --floor-right " + img +
          " --left-device /dev/null --right-device /dev/null --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("either --floor-left/--floor-right or --left-device/--right-device"),
            std::string::npos)
      << r.err;
  r = run("--rig " + rig + " --left-device " + (dir / "no_video0").string() +
          " --right-device /dev/null --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no_video0: no such device"), std::string::npos) << r.err;
  r = run("--rig " + rig +
          " --left-device /dev/null --right-device /dev/null --board 9x6 "
          "--square 0.1 --floor-frames 0");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("max_frames"), std::string::npos) << r.err;
  r = run("--rig " + rig +
          " --left-device /dev/null --right-device /dev/null --board 9x6 "
          "--square 0.1 --save-dir " +
          (dir / "no_such_folder").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("expected an existing folder"), std::string::npos) << r.err;
  // A malformed rig file names itself.
  std::ofstream(dir / "bad_rig.yml") << "%YAML:1.0\n---\nimage_width: [1, 2\n";
  r = run("--rig " + (dir / "bad_rig.yml").string() + " --floor-left " + img + " --floor-right " +
          img + " --board 9x6 --square 0.1");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("bad_rig.yml"), std::string::npos) << r.err;
}

TEST_F(CalibrateFloorCli, PrintsAMarkerThatTheDetectorFinds) {
  const fs::path picture = dir / "marker.png";
  CliRun r = run("--marker-picture " + picture.string() + " --marker-id 7 --marker-px 200");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("wrote ArUco marker 7 (4x4_50)"), std::string::npos) << r.out;
  const cv::Mat m = cv::imread(picture.string());
  EXPECT_EQ(m.size(), cv::Size(250, 250));
  // Found again as a rectified pair of two identical views: id 7, zero disparity is refused.
  const headloc::Rig rig = headloc::make_rectified_rig(m.size(), 200, {125, 125}, 0.1);
  const headloc::MarkerLocation loc = headloc::locate_marker(rig, m, m, 7);
  EXPECT_TRUE(loc.found_left && loc.found_right);
  r = run("--marker-picture " + picture.string() + " --marker-id 50");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("marker id"), std::string::npos) << r.err;
  r = run("--marker-picture " + picture.string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--marker-id ID is required"), std::string::npos) << r.err;
}
