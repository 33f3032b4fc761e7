// The live capture loop on real recorded pairs, each repeated as a camera sees a board held still.
#include <gtest/gtest.h>

#include "headloc/calib/live_capture.h"
#include "live_capture_helpers.h"

namespace headloc {
namespace {

using namespace headloc::calib_test;

TEST(LiveCapture, CapturesStillBoardsThenCalibrates) {
  const auto pairs = sourishg(4, 6);
  int given = 0;
  std::vector<CaptureEvent> events;
  const LiveDisplay display = [&](const LiveFrame& f) {
    events.push_back(f.event);
    return LiveCommand::kNone;
  };
  const LiveCaptureResult r =
      capture_live_views(replay(pairs, kRepeats, &given), options(5), display);
  EXPECT_FALSE(r.quit);
  ASSERT_EQ(r.detected.views.size(), 5u);  // target reached before the sixth pose
  EXPECT_EQ(r.detected.left_images.size(), 5u);
  EXPECT_EQ(r.detected.image_size, cv::Size(640, 360));
  EXPECT_EQ(events[0], CaptureEvent::kMoving);
  EXPECT_EQ(events[kStillFrames], CaptureEvent::kCaptured);
  // The captured views calibrate (a loose bound: 5 views, no outlier pair among them).
  StereoCalibrationOptions co;
  co.compute_uncertainty = false;
  const CalibrateOutcome out =
      calibrate_views(r.detected, options(5).board, co, RectificationMethod::kFusiello);
  EXPECT_LT(out.calibration.rms_px, 0.3);
  EXPECT_NEAR(out.rig.baseline_m(), 0.094, 0.005);
}

}  // namespace
}  // namespace headloc
