// The live capture loop driven by recorded pairs instead of cameras.
#include <gtest/gtest.h>

#include "headloc/calib/live_capture.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "live_capture_helpers.h"

namespace headloc {
namespace {

using namespace headloc::calib_test;

TEST(LiveCapture, QuitAndForcedCapture) {
  const auto pairs = sourishg(4, 1);
  int given = 0, shown = 0;
  const LiveDisplay display = [&](const LiveFrame&) {
    return ++shown == 1 ? LiveCommand::kCapture : LiveCommand::kQuit;
  };
  const LiveCaptureResult r = capture_live_views(replay(pairs, 10, &given), options(5), display);
  EXPECT_TRUE(r.quit);
  EXPECT_EQ(r.frames, 2);
  EXPECT_EQ(r.detected.views.size(), 1u);  // the key press captured the second frame at once
}

TEST(LiveCapture, SourceEndingEarlyIsAnError) {
  const std::vector<std::pair<cv::Mat, cv::Mat>> blank(
      3, {cv::Mat(120, 160, CV_8UC1, cv::Scalar(90)), cv::Mat(120, 160, CV_8UC1, cv::Scalar(90))});
  int given = 0;
  try {
    capture_live_views(replay(blank, 1, &given), options(5));
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(),
                 "the cameras stopped delivering frames after 3 pairs, with 0 views captured; at "
                 "least 3 are needed");
  }
}

TEST(LiveCapture, FrameSizeChangeIsAnError) {
  const std::vector<std::pair<cv::Mat, cv::Mat>> frames = {
      {cv::Mat(120, 160, CV_8UC1, cv::Scalar(90)), cv::Mat(120, 160, CV_8UC1, cv::Scalar(90))},
      {cv::Mat(120, 160, CV_8UC1, cv::Scalar(90)), cv::Mat(60, 80, CV_8UC1, cv::Scalar(90))}};
  int given = 0;
  EXPECT_THROW(capture_live_views(replay(frames, 1, &given), options(5)), Error);
}

}  // namespace
}  // namespace headloc
