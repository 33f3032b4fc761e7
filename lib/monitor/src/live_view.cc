#include "headloc/monitor/live_view.h"
#include "headloc/core/format.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <future>
#include <iomanip>
#include <sstream>

#include <opencv2/highgui.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"

namespace headloc {

namespace {

const cv::Scalar kHazardColor(255, 0, 255);
const cv::Scalar kPersonColor(255, 255, 255);
const cv::Scalar kFootprintColor(255, 255, 0);
constexpr double kMinDepthM = 0.05;  // points nearer the camera plane are not drawn

cv::Point to_pixel(const cv::Point2d& p) {
  return {static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y))};
}

// Text with a dark outline so it reads on any background.
void put_text(cv::Mat& img, const std::string& text, cv::Point at, double scale,
              const cv::Scalar& color) {
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, color, 1, cv::LINE_AA);
}

bool drawable(const cv::Point2d& p) { return std::abs(p.x) < 1e5 && std::abs(p.y) < 1e5; }

}  // namespace

LiveViewGeometry live_view_geometry(const Monitor& monitor) {
  LiveViewGeometry g;
  const cv::Matx34d& p1 = monitor.rig().P1;
  g.K = cv::Matx33d(p1(0, 0), p1(0, 1), p1(0, 2), p1(1, 0), p1(1, 1), p1(1, 2), p1(2, 0), p1(2, 1),
                    p1(2, 2));
  g.floor = monitor.floor_plane();
  g.hazard_left = monitor.config().hazard_left;
  g.zones = monitor.config().zones;
  g.machine_volumes = monitor.config().machine_volumes;
  return g;
}

cv::Scalar banner_color(SafetyState state) {
  switch (state) {
    case SafetyState::kClear:
      return {0, 170, 0};
    case SafetyState::kWarning:
      return {0, 230, 255};
    case SafetyState::kSlow:
      return {0, 140, 255};
    case SafetyState::kStop:
    case SafetyState::kFault:
      return {0, 0, 220};
  }
  return {0, 0, 220};
}

cv::Scalar zone_color(ZoneKind kind) {
  switch (kind) {
    case ZoneKind::kWarning:
      return {0, 230, 255};
    case ZoneKind::kSlow:
      return {0, 140, 255};
    case ZoneKind::kStop:
      return {0, 0, 255};
  }
  return {0, 0, 255};
}

cv::Rect banner_rect(cv::Size s) { return {0, 0, s.width, std::max(14, s.height / 14)}; }

std::optional<cv::Point2d> project_left(const LiveViewGeometry& g, const cv::Vec3d& p) {
  if (!(p[2] > kMinDepthM)) return std::nullopt;
  const cv::Vec3d u = g.K * p;
  return cv::Point2d(u[0] / u[2], u[1] / u[2]);
}

std::vector<std::vector<cv::Point2d>> project_zone_outline(const LiveViewGeometry& g,
                                                           const Zone& zone, int samples) {
  const FloorFrame frame(g.floor, g.hazard_left);
  std::vector<cv::Vec2d> floor_points;
  samples = std::max(8, samples);
  if (zone.box) {
    const FloorBox& b = *zone.box;
    const cv::Vec2d corners[5] = {{b.x_min_m, b.y_min_m},
                                  {b.x_max_m, b.y_min_m},
                                  {b.x_max_m, b.y_max_m},
                                  {b.x_min_m, b.y_max_m},
                                  {b.x_min_m, b.y_min_m}};
    const int per_side = std::max(2, samples / 4);
    for (int side = 0; side < 4; ++side)
      for (int i = 0; i < per_side; ++i) {
        const double a = static_cast<double>(i) / per_side;
        floor_points.push_back(corners[side] * (1 - a) + corners[side + 1] * a);
      }
    floor_points.push_back(corners[4]);
  } else {
    for (int i = 0; i <= samples; ++i) {
      const double a = 2 * CV_PI * i / samples;
      floor_points.push_back({zone.distance_m * std::cos(a), zone.distance_m * std::sin(a)});
    }
  }
  std::vector<std::vector<cv::Point2d>> runs(1);
  for (const cv::Vec2d& xy : floor_points) {
    const std::optional<cv::Point2d> p = project_left(g, frame.to_left(xy));
    if (p && drawable(*p)) {
      runs.back().push_back(*p);
    } else if (!runs.back().empty()) {
      runs.emplace_back();
    }
  }
  if (runs.back().empty()) runs.pop_back();
  return runs;
}

namespace {

void draw_runs(cv::Mat& view, const std::vector<std::vector<cv::Point2d>>& runs,
               const cv::Scalar& color, int thickness) {
  for (const auto& run : runs) {
    std::vector<cv::Point> pts;
    pts.reserve(run.size());
    for (const cv::Point2d& p : run) pts.push_back(to_pixel(p));
    cv::polylines(view, pts, false, color, thickness, cv::LINE_8);
  }
}

// Where an outline's label goes: its point nearest the camera side (largest image row) inside
// the view; (-1, -1) when none is.
cv::Point2d label_point(const std::vector<std::vector<cv::Point2d>>& runs, const cv::Mat& view) {
  cv::Point2d label(-1, -1);
  for (const auto& run : runs)
    for (const cv::Point2d& p : run)
      if (p.y > label.y && p.x >= 0 && p.x < view.cols && p.y < view.rows - 4) label = p;
  return label;
}

// Zones, widest first so that stricter outlines stay on top, each with its name.
void draw_zones(cv::Mat& view, const LiveViewGeometry& g, double scale) {
  std::vector<const Zone*> zones;
  for (const Zone& z : g.zones) zones.push_back(&z);
  std::sort(zones.begin(), zones.end(), [](const Zone* a, const Zone* b) {
    return strictness(state_of(a->kind)) < strictness(state_of(b->kind));
  });
  for (const Zone* z : zones) {
    draw_runs(view, project_zone_outline(g, *z), zone_color(z->kind), 2);
    const cv::Point2d label = label_point(project_zone_outline(g, *z, 24), view);
    if (label.y >= 0)
      put_text(view, z->name, to_pixel(label) + cv::Point(4, -4), scale, zone_color(z->kind));
  }
}

// Machine volumes: the footprint's outline, magenta while suspect, grey when cleared; the
// machine's blobs' cells in the same colour.
void draw_machine_volumes(cv::Mat& view, const LiveViewGeometry& g, const MonitorStep& step,
                          double scale) {
  for (std::size_t k = 0; k < g.machine_volumes.size(); ++k) {
    const MachineVolume& v = g.machine_volumes[k];
    const MachineVolumeStatus* s =
        k < step.machine_volumes.size() ? &step.machine_volumes[k] : nullptr;
    const bool suspect = !s || s->suspect;
    const cv::Scalar color = suspect ? cv::Scalar(255, 0, 255) : cv::Scalar(160, 160, 160);
    const auto runs = project_zone_outline(g, Zone{v.name, ZoneKind::kStop, 0, v.box});
    draw_runs(view, runs, color, 1);
    const cv::Point2d label = label_point(runs, view);
    if (label.y >= 0)
      put_text(view, v.name + (suspect ? " (suspect)" : ""), to_pixel(label) + cv::Point(4, 12),
               scale, color);
    if (s)
      for (const cv::Vec3d& c : s->machine_footprint_left)
        if (const auto q = project_left(g, c); q && drawable(*q))
          cv::circle(view, to_pixel(*q), 2, color, cv::FILLED);
  }
}

// The hazard (a cross) joined to its floor point.
void draw_hazard(cv::Mat& view, const LiveViewGeometry& g, double scale) {
  const auto hazard = project_left(g, g.hazard_left);
  const auto hazard_floor = project_left(g, FloorFrame(g.floor, g.hazard_left).origin_left());
  if (hazard && hazard_floor && drawable(*hazard) && drawable(*hazard_floor))
    cv::line(view, to_pixel(*hazard), to_pixel(*hazard_floor), kHazardColor, 1);
  if (hazard && drawable(*hazard))
    cv::drawMarker(view, to_pixel(*hazard), kHazardColor, cv::MARKER_CROSS,
                   static_cast<int>(20 * scale / 0.5), 2);
}

// Each person: footprint cells, box or circle, and "#track distance" or "body distance".
void draw_people(cv::Mat& view, const LiveViewGeometry& g, const MonitorStep& step, double scale) {
  for (const PersonStatus& p : step.people) {
    for (const cv::Vec3d& c : p.footprint_left)
      if (const auto q = project_left(g, c); q && drawable(*q))
        cv::circle(view, to_pixel(*q), 2, kFootprintColor, cv::FILLED);
    std::string label = p.from_head ? std::string("#") : std::string("body");
    if (p.from_head) label += std::to_string(p.track_id);
    label += ' ';
    label += fixed(p.distance_m, 2);
    label += " m";
    cv::Point at;
    if (!p.box.empty()) {
      cv::rectangle(view, p.box, kPersonColor, 2);
      at = p.box.tl() + cv::Point(0, -4);
    } else if (const auto q = project_left(g, p.p_left); q && drawable(*q)) {
      cv::circle(view, to_pixel(*q), std::max(4, view.cols / 80), kPersonColor, 2);
      at = to_pixel(*q) + cv::Point(8, -8);
      if (p.coasting) label += " (predicted)";
    } else {
      continue;
    }
    const cv::Scalar color = p.zone.empty() ? kPersonColor : cv::Scalar(0, 255, 255);
    put_text(view, label, at, scale, color);
  }
}

// The banner (state, nearest distance, faults), the fault details under it (FAULT only) and the
// frame and latency line at the bottom.
void draw_banner(cv::Mat& view, const MonitorStep& step, bool rectified, double latency_ms,
                 double scale) {
  const cv::Rect banner = banner_rect(view.size());
  view(banner).setTo(banner_color(step.state));
  std::string text(to_string(step.state));
  if (step.nearest_m) text += "  nearest " + fixed(*step.nearest_m, 2) + " m";
  if (!step.faults.empty()) {
    text += "  ";
    for (std::size_t i = 0; i < step.faults.size(); ++i)
      text += (i ? ", " : "") + std::string(to_string(step.faults[i].code));
  }
  const cv::Scalar ink =
      step.state == SafetyState::kWarning ? cv::Scalar(0, 0, 0) : cv::Scalar(255, 255, 255);
  cv::putText(view, text, {6, banner.height - std::max(3, banner.height / 4)},
              cv::FONT_HERSHEY_SIMPLEX, banner.height / 36.0, ink, banner.height >= 28 ? 2 : 1,
              cv::LINE_AA);
  int y = banner.height + static_cast<int>(18 * scale / 0.5);
  if (step.state == SafetyState::kFault)
    for (const Fault& f : step.faults) {
      put_text(view, std::string(to_string(f.code)) + ": " + f.detail, {6, y}, scale * 0.8,
               banner_color(SafetyState::kFault));
      y += static_cast<int>(16 * scale / 0.5);
    }
  put_text(view,
           "frame " + (step.frame.empty() ? std::string("-") : step.frame) + "  latency " +
               fixed(latency_ms, 1) + " ms" + (rectified ? "" : "  (raw image: zones approximate)"),
           {6, view.rows - 6}, scale * 0.8, kPersonColor);
}

}  // namespace

cv::Mat render_live_view(const LiveViewGeometry& g, const cv::Mat& image, bool rectified,
                         const MonitorStep& step, double latency_ms) {
  cv::Mat view;
  if (image.empty())
    view = cv::Mat(480, 640, CV_8UC3, cv::Scalar(40, 40, 40));
  else if (image.channels() == 1)
    cv::cvtColor(image, view, cv::COLOR_GRAY2BGR);
  else
    view = image.clone();
  const double scale = std::max(0.35, view.cols / 1280.0);
  draw_zones(view, g, scale);
  draw_machine_volumes(view, g, step, scale);
  draw_hazard(view, g, scale);
  draw_people(view, g, step, scale);
  draw_banner(view, step, rectified, latency_ms, scale);
  return view;
}

void LiveViewOptions::validate() const {
  require_option(jpeg_quality >= 10 && jpeg_quality <= 100, "view jpeg_quality",
                 std::to_string(jpeg_quality), "10 to 100");
  require_option(!window_title.empty(), "view window_title", "''", "a title");
  require_option(std::isfinite(max_fps) && max_fps >= 0 && max_fps <= 240, "--view-fps",
                 std::to_string(max_fps), "0 (every frame) to 240");
}

LiveView::LiveView(LiveViewGeometry geometry, LiveViewOptions options)
    : geometry_(std::move(geometry)), options_(std::move(options)) {
  options_.validate();
  if (!options_.folder.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(options_.folder, ec);
    if (ec || !std::filesystem::is_directory(options_.folder))
      throw FileError(options_.folder, "cannot make the live view's folder (--view-folder)" +
                                           (ec ? ": " + ec.message() : std::string()));
  }
  std::promise<std::string> window_result;
  std::future<std::string> window_ready = window_result.get_future();
  if (options_.window) {
    const char* x11 = std::getenv("DISPLAY");
    const char* wayland = std::getenv("WAYLAND_DISPLAY");
    if ((!x11 || !*x11) && (!wayland || !*wayland))
      throw Error(
          "--view window: no display (DISPLAY and WAYLAND_DISPLAY are not set); run it in a "
          "desktop session, or use --view-port N and a browser");
  }
  // HighGUI wants one thread for a window's life: the view thread opens, shows and closes it.
  thread_ = std::thread([this, promise = std::move(window_result)]() mutable {
    if (options_.window) {
      try {
        cv::namedWindow(options_.window_title, cv::WINDOW_AUTOSIZE);
        window_open_ = true;
        promise.set_value("");
      } catch (const std::exception& e) {
        promise.set_value(e.what());
        return;
      }
    } else {
      promise.set_value("");
    }
    run();
  });
  const std::string error = window_ready.get();
  if (!error.empty()) {
    thread_.join();
    throw Error("--view window: cannot open a window: " + error);
  }
}

LiveView::~LiveView() { stop(); }

void LiveView::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  new_jpeg_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void LiveView::submit(const MonitorStep& step, const cv::Mat& image, bool rectified,
                      double latency_ms) {
  if (!wants_frames()) return;
  if (options_.max_fps > 0) {
    const std::int64_t now = steady_now_ns();
    if (now < next_submit_ns_) return;
    next_submit_ns_ = now + static_cast<std::int64_t>(1e9 / options_.max_fps);
  }
  Pending p;
  image.copyTo(p.image);  // the pipeline reuses its buffers
  p.rectified = rectified;
  p.step = step;
  p.latency_ms = latency_ms;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_) return;
    pending_ = std::move(p);  // newest wins
  }
  ++submitted_;
  wake_.notify_one();
}

void LiveView::add_viewer() { ++viewers_; }
void LiveView::remove_viewer() { --viewers_; }

LiveJpeg LiveView::wait_jpeg(std::uint64_t after, std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!new_jpeg_.wait_for(lock, timeout, [&] { return stop_ || jpeg_.sequence > after; }) ||
      jpeg_.sequence <= after)
    return {};
  return jpeg_;
}

// The file name: the frame's name when it is a plain one (letters, digits, '.', '_', '-'; a
// replay's "0007"), else the step's index ("step12"), so no name can leave the folder.
std::string live_view_file_name(const std::string& frame, std::uint64_t index) {
  const bool plain =
      !frame.empty() && frame.size() <= 64 && frame.front() != '.' &&
      std::all_of(frame.begin(), frame.end(), [](char c) {
        return std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-';
      });
  return (plain ? frame : "step" + std::to_string(index)) + ".jpg";
}

void LiveView::write_to_folder(const std::vector<std::uint8_t>& bytes, const std::string& frame) {
  // Written beside and renamed, so a reader never sees half a picture.
  const std::filesystem::path file = options_.folder / live_view_file_name(frame, rendered_.load());
  std::filesystem::path part = file;
  part += ".part";
  try {
    if (bytes.empty()) throw Error("JPEG encoding failed");
    {
      std::ofstream out(part, std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char*>(bytes.data()),
                static_cast<std::streamsize>(bytes.size()));
      if (!out.flush()) throw Error("cannot write " + part.string());
    }
    std::filesystem::rename(part, file);
    ++written_;
  } catch (const std::exception&) {
    // The view is an aid: a full disk must not end the monitor. Counted; the next one is tried.
    std::error_code ec;
    std::filesystem::remove(part, ec);
    ++folder_failures_;
  }
}

LiveJpeg LiveView::latest_jpeg() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return jpeg_;
}

void LiveView::run() {
  const std::vector<int> params = {cv::IMWRITE_JPEG_QUALITY, options_.jpeg_quality};
  cv::Mat last_image;
  bool last_rectified = false;
  bool last = false;
  while (!last) {
    std::optional<Pending> p;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      // A window needs its event loop turned even without frames (30 ms: responsive enough).
      wake_.wait_for(lock, std::chrono::milliseconds(window_open_ ? 30 : 1000),
                     [&] { return stop_ || pending_.has_value(); });
      // At the stop a picture still waiting for the folder is written first (a replay's last
      // frame); nothing else is.
      if (stop_ && !(pending_ && !options_.folder.empty())) break;
      last = stop_;
      p = std::exchange(pending_, std::nullopt);
    }
    if (p) {
      // A step without a frame (a stale or lost camera) is drawn on the last image, so the
      // banner never goes on showing the state from before the fault.
      if (p->image.empty()) {
        p->image = last_image;
        p->rectified = last_rectified;
      } else {
        last_image = p->image;
        last_rectified = p->rectified;
      }
      const cv::Mat view =
          render_live_view(geometry_, p->image, p->rectified, p->step, p->latency_ms);
      ++rendered_;
      if (window_open_) cv::imshow(options_.window_title, view);
      // One JPEG for the folder and the stream's viewers.
      const bool to_folder = !options_.folder.empty(), to_viewers = viewers_ > 0;
      auto bytes = std::make_shared<std::vector<std::uint8_t>>();
      if ((to_folder || to_viewers) && !cv::imencode(".jpg", view, *bytes, params)) bytes->clear();
      if (to_folder) write_to_folder(*bytes, p->step.frame);
      if (to_viewers) {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          jpeg_.bytes = std::move(bytes);
          ++jpeg_.sequence;
          jpeg_.size = view.size();
          jpeg_.state = p->step.state;
        }
        ++encoded_;
        new_jpeg_.notify_all();
      }
    }
    if (window_open_) {
      cv::waitKey(1);
      // The user closed the window: stop rendering for it (the monitor goes on).
      if (cv::getWindowProperty(options_.window_title, cv::WND_PROP_VISIBLE) < 1)
        window_open_ = false;
    }
  }
  if (window_open_) {
    cv::destroyWindow(options_.window_title);
    window_open_ = false;
  }
}

}  // namespace headloc
