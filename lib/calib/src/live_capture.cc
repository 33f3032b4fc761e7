#include "headloc/calib/live_capture.h"

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"

namespace headloc {

void LiveCaptureOptions::validate() const {
  board.validate();
  detection.validate();
  capture.validate();
  require_option(min_views >= 3, "live.min_views", std::to_string(min_views), ">= 3");
}

LiveCaptureResult capture_live_views(const PairGrabber& grab, const LiveCaptureOptions& options,
                                     const LiveDisplay& display, const ProgressFn& progress) {
  options.validate();
  Stopwatch watch;
  LiveCaptureResult result;
  DetectedViews& d = result.detected;
  std::optional<CaptureSession> session;
  LiveCommand pending = LiveCommand::kNone;
  cv::Mat left, right;
  for (;;) {
    if (!grab(left, right) || left.empty() || right.empty()) {
      const int n = session ? static_cast<int>(session->views().size()) : 0;
      if (n >= options.min_views) break;
      throw Error("the cameras stopped delivering frames after " + std::to_string(result.frames) +
                  " pairs, with " + std::to_string(n) + " views captured; at least " +
                  std::to_string(options.min_views) + " are needed");
    }
    ++result.frames;
    if (!session) {
      d.image_size = left.size();
      session.emplace(left.size(), options.capture);
    }
    if (left.size() != d.image_size || right.size() != d.image_size)
      throw Error("live frame sizes changed: left " + describe(left) + ", right " +
                  describe(right) + ", the first left frame was " +
                  std::to_string(d.image_size.width) + "x" + std::to_string(d.image_size.height));
    const auto l = detect_board(left, options.board, options.detection);
    const auto r = detect_board(right, options.board, options.detection);
    const CaptureEvent event = session->update(l ? std::optional(l->corners) : std::nullopt,
                                               r ? std::optional(r->corners) : std::nullopt,
                                               pending == LiveCommand::kCapture);
    if (event == CaptureEvent::kCaptured) {
      const long n = static_cast<long>(session->views().size());
      d.views.push_back(session->views().back());
      d.pairs.push_back({n, "live-left-" + std::to_string(n), "live-right-" + std::to_string(n)});
      d.left_images.push_back(left.clone());
      d.right_images.push_back(right.clone());
      if (progress)
        progress(
            "live: captured view " + std::to_string(n) + " of " +
            std::to_string(options.capture.target_views) + ", coverage left " +
            std::to_string(static_cast<int>(100 * session->left_coverage().covered_fraction())) +
            "%, right " +
            std::to_string(static_cast<int>(100 * session->right_coverage().covered_fraction())) +
            "%");
    }
    pending = display ? display(LiveFrame{left, right, l, r, *session, event}) : LiveCommand::kNone;
    if (pending == LiveCommand::kQuit) {
      result.quit = true;
      break;
    }
    if (session->enough_views()) break;
    if (pending == LiveCommand::kCalibrate &&
        static_cast<int>(session->views().size()) >= options.min_views)
      break;
  }
  result.capture_ms = watch.elapsed_ms();
  d.detect_ms = result.capture_ms;
  return result;
}

}  // namespace headloc
