#include "live.h"

#include <cstdio>
#include <memory>

#include <opencv2/calib3d.hpp>
#include <opencv2/highgui.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "headloc/calib/live_capture.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc::app {
namespace {

cv::VideoCapture open_camera(const std::string& device, const std::string& option) {
  if (device.empty()) throw OptionError(option + " is required in live mode");
  if (!std::filesystem::exists(device))
    throw Error(option + " " + device +
                ": no such device (is the camera connected? `ls /dev/video*` lists the cameras)");
  cv::VideoCapture cap;
  if (!cap.open(device, cv::CAP_V4L2) || !cap.isOpened())
    throw Error(option + " " + device + ": cannot be opened as a V4L2 camera");
  return cap;
}

void draw_coverage(cv::Mat& image, const CoverageGrid& grid) {
  cv::Mat overlay = image.clone();
  for (int r = 0; r < grid.rows(); ++r)
    for (int c = 0; c < grid.cols(); ++c)
      if (!grid.covered(c, r))
        cv::rectangle(overlay, grid.cell_rect(c, r), {0, 0, 160}, cv::FILLED);
  cv::addWeighted(overlay, 0.3, image, 0.7, 0, image);
}

cv::Mat bgr(const cv::Mat& image) {
  cv::Mat out;
  if (image.channels() == 1)
    cv::cvtColor(image, out, cv::COLOR_GRAY2BGR);
  else
    out = image.clone();
  return out;
}

// Both images side by side: detected corners, uncovered cells in red, the status line.
LiveCommand show(const LiveFrame& f, const BoardSpec& board, int target_views) {
  cv::Mat l = bgr(f.left), r = bgr(f.right);
  draw_coverage(l, f.session.left_coverage());
  draw_coverage(r, f.session.right_coverage());
  if (f.left_board) cv::drawChessboardCorners(l, board.pattern_size(), f.left_board->corners, true);
  if (f.right_board)
    cv::drawChessboardCorners(r, board.pattern_size(), f.right_board->corners, true);
  cv::Mat both;
  cv::hconcat(l, r, both);
  cv::putText(both,
              to_string(f.event) + "  views " + std::to_string(f.session.views().size()) + "/" +
                  std::to_string(target_views) + "  [space] capture  [c] calibrate  [q] quit",
              {10, 24}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {0, 255, 255}, 2);
  cv::imshow("headloc-calibrate", both);
  const int key = cv::waitKey(1);
  if (key == 'q' || key == 27) return LiveCommand::kQuit;
  if (key == 'c') return LiveCommand::kCalibrate;
  if (key == ' ') return LiveCommand::kCapture;
  return LiveCommand::kNone;
}

}  // namespace

PairGrabber open_live_pair(const std::string& left_device, const std::string& right_device) {
  auto left = std::make_shared<cv::VideoCapture>(open_camera(left_device, "--left-device"));
  auto right = std::make_shared<cv::VideoCapture>(open_camera(right_device, "--right-device"));
  return [left, right](cv::Mat& l, cv::Mat& r) {
    return left->grab() && right->grab() && left->retrieve(l) && right->retrieve(r);
  };
}

int run_live(const LiveOptions& options, const ProgressFn& progress) {
  options.calibrate.validate();
  options.capture.validate();
  cv::VideoCapture left_cam = open_camera(options.left_device, "--left-device");
  cv::VideoCapture right_cam = open_camera(options.right_device, "--right-device");
  // Grab both before retrieving either, so the two exposures are as close as V4L2 allows.
  const PairGrabber grab = [&](cv::Mat& left, cv::Mat& right) {
    return left_cam.grab() && right_cam.grab() && left_cam.retrieve(left) &&
           right_cam.retrieve(right);
  };
  LiveCaptureOptions lo;
  lo.board = options.calibrate.board;
  lo.detection = options.calibrate.detection;
  lo.capture = options.capture;
  lo.min_views = options.calibrate.calibration.min_views;
  LiveDisplay display;
  if (options.show)
    display = [&](const LiveFrame& f) { return show(f, lo.board, lo.capture.target_views); };
  const LiveCaptureResult captured = capture_live_views(grab, lo, display, progress);
  if (captured.quit) {
    if (progress) progress("live: quit, nothing written");
    return 1;
  }
  DetectedViews detected = captured.detected;
  if (!options.save_dir.empty())
    for (size_t i = 0; i < detected.views.size(); ++i) {
      char name[32];
      std::snprintf(name, sizeof name, "%04zu.png", i + 1);
      detected.pairs[i].left = options.save_dir / (std::string("left") + name);
      detected.pairs[i].right = options.save_dir / (std::string("right") + name);
      save_image(detected.pairs[i].left, detected.left_images[i]);
      save_image(detected.pairs[i].right, detected.right_images[i]);
    }
  const CalibrateOutcome outcome = calibrate_views(
      detected, lo.board, options.calibrate.calibration, options.calibrate.rectification, progress);
  write_outputs(outcome, detected, options.calibrate);
  std::printf("stereo rms %.4f px over %d views, baseline %.5f m, epipolar rms %.4f px\n",
              outcome.calibration.rms_px, outcome.calibration.used_view_count(),
              outcome.report.baseline_m, outcome.epipolar.rms_px);
  return 0;
}

}  // namespace headloc::app
