// The live view's picture (real pixels: banner colour per state, zone outlines where the floor
// projection puts them, head boxes, fault text) and its render/encode thread (nothing done while
// nobody watches; one JPEG per frame for viewers; no window without a display).
#include "headloc/monitor/live_view.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

using namespace std::chrono_literals;

const cv::Vec3b kBackground(90, 90, 90);

// A camera 1.5 m above a level floor looking ahead; the hazard 5 m ahead, 1 m above the floor.
LiveViewGeometry geometry() {
  LiveViewGeometry g;
  g.K = cv::Matx33d(500, 0, 320, 0, 500, 240, 0, 0, 1);
  g.floor = cv::Vec4d(0, -1, 0, 1.5);
  g.hazard_left = cv::Vec3d(0, 0.5, 5.0);
  Zone box;
  box.name = "danger";
  box.kind = ZoneKind::kStop;
  box.box = FloorBox{-0.4, 0.4, -0.3, 0.3};
  g.zones = {{"approach", ZoneKind::kWarning, 1.2}, box};
  return g;
}

cv::Mat background() { return cv::Mat(480, 640, CV_8UC3, cv::Scalar(90, 90, 90)); }

MonitorStep step_in(SafetyState state) {
  MonitorStep s;
  s.state = state;
  s.frame = "0042";
  return s;
}

cv::Vec3b bgr(const cv::Scalar& s) {
  return cv::Vec3b(static_cast<uchar>(s[0]), static_cast<uchar>(s[1]), static_cast<uchar>(s[2]));
}

TEST(LiveViewPicture, TheBannerHasTheStatesColour) {
  const LiveViewGeometry g = geometry();
  const cv::Rect banner = banner_rect({640, 480});
  EXPECT_EQ(banner.width, 640);
  EXPECT_GE(banner.height, 14);
  for (const SafetyState s : {SafetyState::kClear, SafetyState::kWarning, SafetyState::kSlow,
                              SafetyState::kStop, SafetyState::kFault}) {
    const cv::Mat view = render_live_view(g, background(), true, step_in(s), 12.5);
    ASSERT_EQ(view.size(), cv::Size(640, 480));
    ASSERT_EQ(view.type(), CV_8UC3);
    // The right end of the banner holds no text.
    EXPECT_EQ(view.at<cv::Vec3b>(banner.height / 2, 636), bgr(banner_color(s))) << s;
    EXPECT_EQ(view.at<cv::Vec3b>(2, 600), bgr(banner_color(s))) << s;
  }
  // Four distinct colours (STOP and FAULT share red).
  EXPECT_NE(bgr(banner_color(SafetyState::kClear)), bgr(banner_color(SafetyState::kWarning)));
  EXPECT_NE(bgr(banner_color(SafetyState::kWarning)), bgr(banner_color(SafetyState::kSlow)));
  EXPECT_NE(bgr(banner_color(SafetyState::kSlow)), bgr(banner_color(SafetyState::kStop)));
  EXPECT_EQ(bgr(banner_color(SafetyState::kClear)), cv::Vec3b(0, 170, 0));
  EXPECT_EQ(bgr(banner_color(SafetyState::kFault)), bgr(banner_color(SafetyState::kStop)));
}

TEST(LiveViewPicture, ZoneOutlinesAreDrawnWhereTheFloorProjects) {
  const LiveViewGeometry g = geometry();
  const cv::Mat view = render_live_view(g, background(), true, step_in(SafetyState::kClear), 0);
  const cv::Rect banner = banner_rect(view.size());
  for (const Zone& z : g.zones) {
    const auto runs = project_zone_outline(g, z, 200);
    ASSERT_EQ(runs.size(), 1u) << z.name << ": all of it is in front of the camera";
    int checked = 0, coloured = 0;
    for (const cv::Point2d& p : runs[0]) {
      const cv::Point q(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
      if (q.x < 0 || q.y <= banner.height || q.x >= view.cols || q.y >= view.rows) continue;
      ++checked;
      if (view.at<cv::Vec3b>(q) == bgr(zone_color(z.kind))) ++coloured;
    }
    ASSERT_GT(checked, 50) << z.name;
    // Labels and the crossing of the two outlines cover a few points.
    EXPECT_GT(coloured, checked * 9 / 10) << z.name << ": " << coloured << " of " << checked;
  }
  // The projection itself: the disc's point nearest the camera, floor (0, -1.2) = (0, 1.5, 3.8).
  const auto near = project_left(g, {0, 1.5, 3.8});
  ASSERT_TRUE(near);
  EXPECT_NEAR(near->x, 320, 1e-9);
  EXPECT_NEAR(near->y, 240 + 500 * 1.5 / 3.8, 1e-9);
  EXPECT_EQ(view.at<cv::Vec3b>(cvRound(near->y), 320), bgr(zone_color(ZoneKind::kWarning)));
  // Inside the rings, away from the hazard marker: the image is untouched.
  const auto inside = project_left(g, {0.6, 1.5, 5.0});
  ASSERT_TRUE(inside);
  EXPECT_EQ(view.at<cv::Vec3b>(cvRound(inside->y), cvRound(inside->x)), kBackground);
  // Behind the camera nothing is projected.
  EXPECT_FALSE(project_left(g, {0, 1.5, -1.0}));
}

TEST(LiveViewPicture, HeadsFaultsAndTheFrameAreDrawn) {
  const LiveViewGeometry g = geometry();
  MonitorStep s = step_in(SafetyState::kFault);
  s.faults = {{FaultCode::kCameraLost, "right camera /dev/video2: device error or unplugged"}};
  PersonStatus p;
  p.track_id = 7;
  p.box = cv::Rect(100, 200, 40, 50);
  p.p_left = {-1.0, -0.2, 4.0};
  p.distance_m = 1.41;
  s.people.push_back(p);
  PersonStatus blob;
  blob.from_head = false;
  blob.p_left = {0.5, 1.5, 4.5};
  blob.footprint_left = {{0.5, 1.5, 4.5}, {0.6, 1.5, 4.5}};
  s.people.push_back(blob);
  const cv::Mat plain = render_live_view(g, background(), true, step_in(SafetyState::kFault), 0);
  const cv::Mat view = render_live_view(g, background(), true, s, 33.3);
  // The head box's left edge, half way down.
  EXPECT_EQ(view.at<cv::Vec3b>(225, 100), cv::Vec3b(255, 255, 255));
  // The footprint dots (cyan) at their projections.
  const auto dot = project_left(g, blob.footprint_left[1]);
  ASSERT_TRUE(dot);
  EXPECT_EQ(view.at<cv::Vec3b>(cvRound(dot->y), cvRound(dot->x)), cv::Vec3b(255, 255, 0));
  // The fault's detail in red under the banner (absent without faults).
  const cv::Rect banner = banner_rect(view.size());
  const cv::Rect below(0, banner.height, 640, 30);
  cv::Mat red_here, red_plain;
  cv::inRange(view(below), cv::Scalar(0, 0, 200), cv::Scalar(40, 40, 255), red_here);
  cv::inRange(plain(below), cv::Scalar(0, 0, 200), cv::Scalar(40, 40, 255), red_plain);
  EXPECT_GT(cv::countNonZero(red_here), 50);
  EXPECT_EQ(cv::countNonZero(red_plain), 0);
  // A grey input works too.
  const cv::Mat grey(480, 640, CV_8U, cv::Scalar(90));
  EXPECT_EQ(render_live_view(g, grey, false, s, 1).type(), CV_8UC3);
}

TEST(LiveViewThread, NothingIsDoneWhileNobodyWatches) {
  LiveView view(geometry());
  EXPECT_FALSE(view.wants_frames());
  for (int i = 0; i < 5; ++i) view.submit(step_in(SafetyState::kClear), background(), true, 1);
  EXPECT_EQ(view.submitted(), 0u);
  EXPECT_EQ(view.rendered(), 0u);
  EXPECT_FALSE(view.latest_jpeg().bytes);
}

TEST(LiveViewThread, AViewerGetsDecodableJpegsOfTheFrameSize) {
  LiveView view(geometry());
  view.add_viewer();
  ASSERT_TRUE(view.wants_frames());
  std::uint64_t seen = 0;
  for (const SafetyState s : {SafetyState::kSlow, SafetyState::kStop}) {
    LiveJpeg j;
    // Frames keep coming (as from the run loop) until one of this state is encoded (an earlier
    // frame may still be on its way); bounded.
    for (int i = 0; i < 500 && !(j.bytes && j.state == s); ++i) {
      view.submit(step_in(s), background(), true, 1);
      const LiveJpeg next = view.wait_jpeg(seen, 20ms);
      if (next.bytes) {
        EXPECT_GT(next.sequence, seen);
        seen = next.sequence;
        j = next;
      }
    }
    ASSERT_TRUE(j.bytes);
    ASSERT_EQ(j.state, s);
    EXPECT_EQ(j.size, cv::Size(640, 480));
    const cv::Mat decoded = cv::imdecode(*j.bytes, cv::IMREAD_COLOR);
    ASSERT_EQ(decoded.size(), cv::Size(640, 480));
    const cv::Vec3b banner = decoded.at<cv::Vec3b>(5, 630);
    const cv::Vec3b want = bgr(banner_color(s));
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(banner[c], want[c], 40) << s;
  }
  view.remove_viewer();
  EXPECT_FALSE(view.wants_frames());
  view.stop();
  EXPECT_FALSE(view.wait_jpeg(view.latest_jpeg().sequence, 5s).bytes)
      << "a stopped view wakes its waiters at once";
}

TEST(LiveViewThread, FramesBeyondTheRateCapAreSkippedBeforeAnyCopy) {
  LiveViewOptions o;
  o.max_fps = 0.1;  // one frame per 10 s: the loop below stays within one interval
  LiveView view(geometry(), o);
  view.add_viewer();
  // The frame and the step are made once: the loop is only the 50 calls (fast even under
  // ThreadSanitizer on a loaded machine, where a new frame per call made it last over 2 s).
  const cv::Mat image = background();
  const MonitorStep step = step_in(SafetyState::kClear);
  for (int i = 0; i < 50; ++i) view.submit(step, image, true, 1);
  EXPECT_EQ(view.submitted(), 1u);
  view.remove_viewer();
  o.max_fps = -1;
  EXPECT_THROW(o.validate(), Error);
  o.max_fps = 0;  // every frame
  EXPECT_NO_THROW(o.validate());
}

TEST(LiveViewFolder, PlainFrameNamesNameThePicturesAndNoNameLeavesTheFolder) {
  EXPECT_EQ(live_view_file_name("0007", 3), "0007.jpg");
  EXPECT_EQ(live_view_file_name("cam_2026-12-25.1", 3), "cam_2026-12-25.1.jpg");
  EXPECT_EQ(live_view_file_name("", 3), "step3.jpg");  // a step without a frame
  EXPECT_EQ(live_view_file_name("../../etc/passwd", 4), "step4.jpg");
  EXPECT_EQ(live_view_file_name("a/b", 5), "step5.jpg");
  EXPECT_EQ(live_view_file_name(".hidden", 6), "step6.jpg");
  EXPECT_EQ(live_view_file_name("frame 1", 7), "step7.jpg");
  EXPECT_EQ(live_view_file_name(std::string(65, 'x'), 8), "step8.jpg");
}

TEST(LiveViewFolder, EveryRenderedPictureIsWrittenTheLastOneAtTheStop) {
  const std::filesystem::path dir = test::process_temp_dir("live_view_folder") / "views";
  LiveViewOptions o;
  o.max_fps = 0;
  o.folder = dir;  // made by the view
  LiveView view(geometry(), o);
  ASSERT_TRUE(view.wants_frames()) << "a folder watches every frame";
  MonitorStep s = step_in(SafetyState::kStop);
  s.frame = "0003";
  view.submit(s, background(), true, 1);
  view.stop();  // the frame still waiting is written before the thread ends
  EXPECT_EQ(view.written(), 1u);
  EXPECT_EQ(view.folder_failures(), 0u);
  const cv::Mat picture = cv::imread((dir / "0003.jpg").string(), cv::IMREAD_COLOR);
  ASSERT_EQ(picture.size(), cv::Size(640, 480));
  const cv::Vec3b banner = picture.at<cv::Vec3b>(5, 630);
  const cv::Vec3b want = bgr(banner_color(SafetyState::kStop));
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(banner[c], want[c], 40);
  EXPECT_FALSE(std::filesystem::exists(dir / "0003.jpg.part"));
}

TEST(LiveViewFolder, AFolderThatCannotBeMadeIsAClearErrorAndAFailedWriteIsCounted) {
  const std::filesystem::path base = test::process_temp_dir("live_view_folder_bad");
  std::ofstream(base / "file") << "not a folder";
  LiveViewOptions o;
  o.folder = base / "file";
  EXPECT_THROW(LiveView(geometry(), o), FileError);
  o.folder = base / "file" / "below";
  EXPECT_THROW(LiveView(geometry(), o), FileError);
  // The folder removed under a running view: the write fails, is counted, the view goes on.
  o.folder = base / "gone";
  o.max_fps = 0;
  LiveView view(geometry(), o);
  std::filesystem::remove_all(o.folder);
  view.submit(step_in(SafetyState::kClear), background(), true, 1);
  view.stop();
  EXPECT_EQ(view.written(), 0u);
  EXPECT_EQ(view.folder_failures(), 1u);
}

TEST(LiveViewThread, AWindowWithoutADisplayIsAClearError) {
  const char* display = std::getenv("DISPLAY");
  const char* wayland = std::getenv("WAYLAND_DISPLAY");
  const std::string saved_display = display ? display : "";
  const std::string saved_wayland = wayland ? wayland : "";
  ::unsetenv("DISPLAY");
  ::unsetenv("WAYLAND_DISPLAY");
  LiveViewOptions o;
  o.window = true;
  std::string message;
  try {
    LiveView view(geometry(), o);
  } catch (const Error& e) {
    message = e.what();
  }
  if (display) ::setenv("DISPLAY", saved_display.c_str(), 1);
  if (wayland) ::setenv("WAYLAND_DISPLAY", saved_wayland.c_str(), 1);
  EXPECT_NE(message.find("--view window: no display"), std::string::npos) << message;
  EXPECT_NE(message.find("--view-port"), std::string::npos) << message;
}

}  // namespace
}  // namespace headloc
