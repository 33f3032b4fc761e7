// The real OAK-D clip (data/oak) and `headloc oak-import`, which made it: the replay reads back,
// the rig rectifies the real pair (matched features on one row), and the command refuses bad input.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/core/stats.h"
#include "headloc/io/replay.h"
#include "headloc/stereo/rectifier.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const fs::path kOak = fs::path(HEADLOC_SOURCE_DIR) / "data/oak";
const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/headloc";

struct Result {
  int code;
  std::string output;
};
Result run(const std::string& args) {
  const std::string cmd = kBin + " " + args + " 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  if (pipe == nullptr) return {-1, "popen failed"};
  std::string out;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, pipe)) out += buf;
  const int status = pclose(pipe);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

TEST(OakClip, ReplayAndRigReadBack) {
  const std::vector<ReplayEntry> frames = list_replay(kOak / "clip");
  ASSERT_EQ(frames.size(), 8u);
  ASSERT_TRUE(frames[0].t_left_ns.has_value());
  EXPECT_EQ(*frames[1].t_left_ns - *frames[0].t_left_ns, 9 * 33'333'333);  // every 9th frame
  const Rig rig = read_rig(kOak / "clip/rig.yml");
  EXPECT_EQ(rig.image_size, cv::Size(1280, 800));
  EXPECT_NEAR(rig.focal_px(), 929, 3);           // SOURCE.txt: stereoRectify gives about 929 px
  EXPECT_NEAR(rig.baseline_m(), 0.0738, 0.001);  // 7.38 cm
  EXPECT_EQ(rig.D1.cols, 14);
}

// On the rectified real pair, ORB matches lie on one row (the rig is right): median |dv| < 1.5 px.
TEST(OakClip, RigRectifiesTheRealPair) {
  const Rig rig = read_rig(kOak / "clip/rig.yml");
  const Rectifier rect(rig);
  const std::vector<ReplayEntry> frames = list_replay(kOak / "clip");
  cv::Mat l = load_image(frames[0].left, ImageMode::kGray);
  cv::Mat r = load_image(frames[0].right, ImageMode::kGray);
  cv::Mat lr, rr;
  rect.rectify(l, r, lr, rr);
  const auto orb = cv::ORB::create(3000);
  std::vector<cv::KeyPoint> kl, kr;
  cv::Mat dl, dr;
  orb->detectAndCompute(lr, cv::noArray(), kl, dl);
  orb->detectAndCompute(rr, cv::noArray(), kr, dr);
  std::vector<cv::DMatch> matches;
  cv::BFMatcher(cv::NORM_HAMMING, true).match(dl, dr, matches);
  std::vector<double> dv;
  for (const cv::DMatch& m : matches) {
    const cv::Point2f a = kl[static_cast<size_t>(m.queryIdx)].pt;
    const cv::Point2f b = kr[static_cast<size_t>(m.trainIdx)].pt;
    const float disparity = a.x - b.x;
    if (m.distance < 40 && disparity > 0 && disparity < 80) {
      dv.push_back(std::abs(static_cast<double>(a.y - b.y)));
    }
  }
  ASSERT_GT(dv.size(), 50u);
  EXPECT_LT(median(dv), 1.5);
}

TEST(OakImport, ConvertsVideosAndRefusesBadInput) {
  const fs::path d = fs::temp_directory_path() / ("headloc_oak_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  // Two tiny MJPG videos at the calibration's size (OpenCV writes these without FFmpeg).
  for (const char* name : {"l.avi", "r.avi"}) {
    cv::VideoWriter w((d / name).string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                      {1280, 800});
    ASSERT_TRUE(w.isOpened());
    for (int i = 0; i < 5; ++i) w.write(cv::Mat(800, 1280, CV_8UC3, cv::Scalar(20 * i, 0, 0)));
  }
  const std::string base = "oak-import --left " + (d / "l.avi").string() + " --right " +
                           (d / "r.avi").string() + " --calib ";
  const Result ok = run(base + (kOak / "calib.json").string() + " --out " +
                        (d / "replay").string() + " --first 1 --count 2 --format .png");
  ASSERT_EQ(ok.code, 0) << ok.output;
  EXPECT_EQ(list_replay(d / "replay").size(), 2u);
  EXPECT_NEAR(read_rig(d / "replay/rig.yml").focal_px(), 929, 3);
  // The same folder again: the recorder refuses to mix recordings.
  EXPECT_NE(run(base + (kOak / "calib.json").string() + " --out " + (d / "replay").string()).code,
            0);
  std::ofstream(d / "bad.json") << "{\"cameraData\": [[1, {\"width\": 1280}]]}";
  const Result bad = run(base + (d / "bad.json").string() + " --out " + (d / "r2").string());
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.output.find("bad.json"), std::string::npos) << bad.output;
  std::ofstream(d / "notjson.json") << "cameraData: 1";
  EXPECT_EQ(run(base + (d / "notjson.json").string() + " --out " + (d / "r3").string()).code, 1);
  EXPECT_NE(
      run(base + (kOak / "calib.json").string() + " --out " + (d / "r4").string() + " --count 0")
          .code,
      0);
  fs::remove_all(d);
}

}  // namespace
}  // namespace headloc
