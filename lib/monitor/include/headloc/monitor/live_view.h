// The live view: an annotated picture of each processed frame, and the thread that renders and
// JPEG-encodes it for viewers (a HighGUI window, the MJPEG server in view_server.h).
//
// Picture (render_live_view): the left rectified image (or the raw left image when the pipeline
// gives none: then the zones are drawn with the rectified intrinsics, approximately), with
//  - each zone's outline on the floor: points sampled along the disc or box edge in the hazard's
//    floor frame (zones.h), u = K p / z with the left rectified K (P1's left 3x3); yellow warning,
//    orange slow, red stop, and the zone's name;
//  - the hazard (magenta cross) and its floor point, joined by a line;
//  - each person: the head box (or a circle at the projected position when coasting or from
//    presence) with "#id d.dd m" (distance to the hazard on the floor); presence footprints as
//    cyan dots;
//  - a banner across the top in the state's colour (banner_color: CLEAR green, WARNING yellow,
//    SLOW orange, STOP red, FAULT red) with the state, the nearest distance and, in FAULT, the
//    fault codes; frame name and latency at the bottom.
//
// Threads: submit() is called by the processing thread after a frame's outputs are written. It
// returns at once when nobody watches (no window, no stream client, no snapshot waiting): the view
// then costs one atomic load per frame. Otherwise it copies the image into a one-slot mailbox
// (newest wins) and the view's own thread renders it, shows it in the window and, only when a JPEG
// viewer waits, encodes it once for all of them. Processing never waits for a viewer.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/monitor/monitor.h"
#include "headloc/monitor/zones.h"

namespace headloc {

struct LiveViewGeometry {
  cv::Matx33d K = cv::Matx33d::eye();  // left rectified intrinsics, pixels
  cv::Vec4d floor{0, -1, 0, 0};        // floor plane, left rectified frame, n up
  cv::Vec3d hazard_left{0, 0, 0};      // metres
  std::vector<Zone> zones;
  std::vector<MachineVolume> machine_volumes;  // drawn as floor outlines (suspect: magenta)
};
// From the monitor's config, rig and floor plane.
LiveViewGeometry live_view_geometry(const Monitor& monitor);

// Banner colour (BGR) of a state.
cv::Scalar banner_color(SafetyState state);
// Outline colour (BGR) of a zone kind.
cv::Scalar zone_color(ZoneKind kind);
// The banner's rectangle on an image of this size (full width, at the top).
cv::Rect banner_rect(cv::Size image_size);

// The pixel of a point of the left rectified frame; nullopt behind (or nearly at) the camera.
std::optional<cv::Point2d> project_left(const LiveViewGeometry& g, const cv::Vec3d& p_left);
// The zone's outline on the floor, sampled at `samples` points (a disc) or along each side (a
// box), projected; runs of visible points (points behind the camera split it).
std::vector<std::vector<cv::Point2d>> project_zone_outline(const LiveViewGeometry& g,
                                                           const Zone& zone, int samples = 120);

// The annotated picture (a new 8-bit BGR image of image's size). image: 8-bit BGR or grey.
// rectified false marks the picture "raw" (zones approximate). latency_ms: capture to outputs.
cv::Mat render_live_view(const LiveViewGeometry& g, const cv::Mat& image, bool rectified,
                         const MonitorStep& step, double latency_ms);

// The name a picture of frame gets in LiveViewOptions::folder: "<frame>.jpg" when frame is a plain
// name (1-64 of letters, digits, '.', '_', '-', not starting with '.'), else "step<index>.jpg".
std::string live_view_file_name(const std::string& frame, std::uint64_t index);

struct LiveViewOptions {
  bool window = false;                           // show the view in a HighGUI window
  std::string window_title = "headloc-monitor";  // the window's title
  int jpeg_quality = 80;                         // JPEG quality for the stream, [10, 100]
  double max_fps = 15;  // views per second at most (frames in between are skipped on the
                        // processing thread, before any copy); 0 = every frame; [0, 240]
  // Non-empty: every rendered picture is also written there as <frame name>.jpg (an existing
  // folder, or one that can be made; checked at construction: Error). The view thread writes
  // it, so a slow disk delays the next picture, never processing; a frame handed over while the
  // previous one is still being written replaces it in the mailbox and is not written (the
  // file names tell). A failed write is counted (folder_failures) and the view goes on.
  std::filesystem::path folder;
  void validate() const;
};

// One encoded picture.
struct LiveJpeg {
  std::shared_ptr<const std::vector<std::uint8_t>> bytes;  // null: none yet
  std::uint64_t sequence = 0;                              // 1, 2, ... per encoded picture
  cv::Size size;
  SafetyState state = SafetyState::kFault;
};

class LiveView {
 public:
  // Starts the view thread. With options.window, opens the window and throws Error if there is
  // no display (DISPLAY / WAYLAND_DISPLAY unset) or HighGUI cannot open one.
  LiveView(LiveViewGeometry geometry, LiveViewOptions options = {});
  ~LiveView();  // stops the thread, closes the window, wakes every waiting viewer
  LiveView(const LiveView&) = delete;
  LiveView& operator=(const LiveView&) = delete;

  // True while somebody watches (cheap: one atomic load).
  bool wants_frames() const {
    return viewers_.load(std::memory_order_relaxed) > 0 || window_open_ || !options_.folder.empty();
  }
  // Hands a processed frame to the view thread (copies the image; never waits). Skipped when the
  // previous accepted frame is less than 1 / max_fps old. One calling thread (the processing one).
  // An empty image (a step without a frame: stale or lost camera) is drawn on the last image.
  void submit(const MonitorStep& step, const cv::Mat& image, bool rectified, double latency_ms);

  // JPEG viewers (the server): while a viewer is registered, frames are rendered and encoded.
  void add_viewer();
  void remove_viewer();
  // The newest JPEG with a sequence after after_sequence, waiting up to timeout (or until the
  // view stops): bytes is null on timeout.
  LiveJpeg wait_jpeg(std::uint64_t after_sequence, std::chrono::milliseconds timeout);
  LiveJpeg latest_jpeg() const;

  std::uint64_t rendered() const { return rendered_; }
  std::uint64_t encoded() const { return encoded_; }
  std::uint64_t submitted() const { return submitted_; }
  std::uint64_t written() const { return written_; }  // pictures written to options.folder
  std::uint64_t folder_failures() const { return folder_failures_; }
  bool window_open() const { return window_open_; }
  // Stops the thread and wakes every waiter (the destructor calls it).
  void stop();

 private:
  struct Pending {
    cv::Mat image;
    bool rectified = true;
    MonitorStep step;
    double latency_ms = 0;
  };
  void run();
  // The picture's JPEG (empty: its encoding failed) as options_.folder / <frame>.jpg.
  void write_to_folder(const std::vector<std::uint8_t>& bytes, const std::string& frame);

  LiveViewGeometry geometry_;
  LiveViewOptions options_;
  std::atomic<int> viewers_{0};
  std::atomic<bool> window_open_{false};
  std::atomic<std::uint64_t> rendered_{0}, encoded_{0}, submitted_{0}, written_{0},
      folder_failures_{0};
  std::int64_t next_submit_ns_ = 0;  // submit() only
  mutable std::mutex mutex_;
  std::condition_variable wake_;      // a frame pending, or stop
  std::condition_variable new_jpeg_;  // a JPEG encoded, or stop
  std::optional<Pending> pending_;
  LiveJpeg jpeg_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace headloc
