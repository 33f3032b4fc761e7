#include "live.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/highgui.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc::app {
namespace {

cv::VideoCapture open_camera(const std::string& device, const std::string& option) {
  if (device.empty()) throw OptionError(option + " is required in live mode");
  if (!std::filesystem::exists(device))
    throw Error(option + " " + device + ": no such device (is the camera connected? `ls " +
                "/dev/video*` lists the cameras)");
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

}  // namespace

int run_live(const LiveOptions& options, const ProgressFn& progress) {
  options.calibrate.validate();
  options.capture.validate();
  cv::VideoCapture left_cam = open_camera(options.left_device, "--left-device");
  cv::VideoCapture right_cam = open_camera(options.right_device, "--right-device");
  cv::Mat left, right;
  if (!left_cam.read(left) || left.empty())
    throw Error("--left-device " + options.left_device + ": no frame");
  if (!right_cam.read(right) || right.empty())
    throw Error("--right-device " + options.right_device + ": no frame");
  require_same_shape(left, right, "the live cameras");
  CaptureSession session(left.size(), options.capture);
  std::vector<ImagePair> saved;
  bool calibrate_now = false;
  while (!calibrate_now) {
    if (!left_cam.grab() || !right_cam.grab() || !left_cam.retrieve(left) ||
        !right_cam.retrieve(right) || left.empty() || right.empty())
      throw Error("a live camera stopped delivering frames");
    const auto l = detect_board(left, options.calibrate.board, options.calibrate.detection);
    const auto r = detect_board(right, options.calibrate.board, options.calibrate.detection);
    int key = -1;
    if (options.show) key = cv::waitKey(1);
    if (key == 'q' || key == 27) return 1;
    if (key == 'c' && session.views().size() >= 3) calibrate_now = true;
    const CaptureEvent event =
        session.update(l ? std::optional(l->corners) : std::nullopt,
                       r ? std::optional(r->corners) : std::nullopt, key == ' ');
    if (event == CaptureEvent::kCaptured) {
      const long n = static_cast<long>(session.views().size());
      if (!options.save_dir.empty()) {
        char name[32];
        std::snprintf(name, sizeof name, "%04ld", n);
        ImagePair p{n, options.save_dir / (std::string("left") + name + ".png"),
                    options.save_dir / (std::string("right") + name + ".png")};
        save_image(p.left, left);
        save_image(p.right, right);
        saved.push_back(p);
      }
      if (progress)
        progress(
            "live: captured view " + std::to_string(n) + ", coverage left " +
            std::to_string(static_cast<int>(100 * session.left_coverage().covered_fraction())) +
            "%, right " +
            std::to_string(static_cast<int>(100 * session.right_coverage().covered_fraction())) +
            "%");
    }
    if (session.enough_views()) calibrate_now = true;
    if (options.show) {
      cv::Mat lv = left.clone(), rv = right.clone();
      if (lv.channels() == 1) cv::cvtColor(lv, lv, cv::COLOR_GRAY2BGR);
      if (rv.channels() == 1) cv::cvtColor(rv, rv, cv::COLOR_GRAY2BGR);
      draw_coverage(lv, session.left_coverage());
      draw_coverage(rv, session.right_coverage());
      if (l)
        cv::drawChessboardCorners(lv, options.calibrate.board.pattern_size(), l->corners, true);
      if (r)
        cv::drawChessboardCorners(rv, options.calibrate.board.pattern_size(), r->corners, true);
      cv::Mat both;
      cv::hconcat(lv, rv, both);
      cv::putText(both,
                  to_string(event) + "  views " + std::to_string(session.views().size()) + "/" +
                      std::to_string(options.capture.target_views) +
                      "  [space] capture  [c] calibrate  [q] quit",
                  {10, 24}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {0, 255, 255}, 2);
      cv::imshow("headloc-calibrate", both);
    }
  }
  DetectedViews detected;
  detected.views = session.views();
  detected.image_size = left.size();
  for (size_t i = 0; i < detected.views.size(); ++i) {
    const long n = detected.views[i].index;
    detected.pairs.push_back(i < saved.size() ? saved[i]
                                              : ImagePair{n, "live-left-" + std::to_string(n),
                                                          "live-right-" + std::to_string(n)});
  }
  CalibrateOptions out = options.calibrate;
  if (saved.size() != detected.views.size()) out.preview.clear();  // no images to show
  const CalibrateOutcome outcome =
      calibrate_views(detected, out.board, out.calibration, out.rectification, progress);
  write_outputs(outcome, detected, out);
  if (progress) progress("live: stereo rms " + std::to_string(outcome.calibration.rms_px) + " px");
  return 0;
}

}  // namespace headloc::app
