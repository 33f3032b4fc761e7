#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "fake_v4l2.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/io/replay.h"
#include "headloc/io/v4l2.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing_v4l2::FakeFrame;
using testing_v4l2::FakeV4l2;

constexpr std::int64_t kMs = 1000000;

fs::path temp_dir(const std::string& name) {
  const fs::path p =
      fs::temp_directory_path() / ("headloc_io_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

cv::Mat pattern(int seed, cv::Size size = {64, 48}) {
  cv::Mat img(size, CV_8UC3);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  return img;
}

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "message: " << (text)

TEST(Replay, RecorderAndReplayRoundTrip) {
  const fs::path dir = temp_dir("roundtrip");
  {
    ReplayRecorder rec(dir / "rec");
    for (int i = 0; i < 3; ++i) {
      StereoFrame f;
      f.left = pattern(i);
      f.right = pattern(10 + i);
      f.t_left_ns = 1000 * kMs + i * 33 * kMs;
      f.t_right_ns = f.t_left_ns + 2 * kMs;
      EXPECT_EQ(rec.write(f), i == 0 ? "0000" : i == 1 ? "0001" : "0002");
    }
    EXPECT_EQ(rec.written(), 3u);
  }
  const auto entries = list_replay(dir / "rec");
  ASSERT_EQ(entries.size(), 3u);
  EXPECT_EQ(entries[2].name, "0002");
  EXPECT_EQ(entries[2].t_left_ns, 1000 * kMs + 66 * kMs);
  EXPECT_EQ(entries[2].t_right_ns, 1000 * kMs + 68 * kMs);
  ReplayOptions o;
  o.rebase_timestamps = false;
  ReplaySource src(dir / "rec", o);
  for (int i = 0; i < 3; ++i) {
    const FrameRead r = src.read(100ms);
    ASSERT_EQ(r.status, ReadStatus::kFrame);
    EXPECT_EQ(cv::norm(r.frame.left, pattern(i), cv::NORM_INF), 0);  // PNG is lossless
    EXPECT_EQ(cv::norm(r.frame.right, pattern(10 + i), cv::NORM_INF), 0);
    EXPECT_EQ(r.frame.t_right_ns - r.frame.t_left_ns, 2 * kMs);
    ASSERT_TRUE(r.frame.recording_time_s);
    EXPECT_NEAR(*r.frame.recording_time_s, i * 0.033, 1e-9);
  }
  EXPECT_EQ(src.read(100ms).status, ReadStatus::kEnd);
  EXPECT_EQ(src.stats().delivered, 3u);
  // A second recording into the same folder is refused.
  EXPECT_CONTAINS(error_of([&] { ReplayRecorder again(dir / "rec"); }),
                  "already holds a recording");
  fs::remove_all(dir);
}

TEST(Replay, JpegFramesWithoutTimestampsUseTheNominalRate) {
  const fs::path dir = temp_dir("jpg");
  fs::create_directories(dir / "frames");
  for (int i = 0; i < 2; ++i) {
    cv::imwrite((dir / "frames" / ("000" + std::to_string(i) + "_left.jpg")).string(), pattern(i));
    cv::imwrite((dir / "frames" / ("000" + std::to_string(i) + "_right.jpg")).string(), pattern(i));
  }
  ReplaySource src(dir);
  EXPECT_EQ(src.size(), 2u);
  src.read(10ms);
  const FrameRead r = src.read(10ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  EXPECT_EQ(r.frame.name, "0001");
  EXPECT_NEAR(*r.frame.recording_time_s, 1.0 / 30, 1e-9);
  EXPECT_EQ(r.frame.t_left_ns, r.frame.t_right_ns);
  EXPECT_LT(std::abs(r.frame.t_left_ns - steady_now_ns()), 1000 * kMs);  // rebased to now
  fs::remove_all(dir);
}

TEST(Replay, MalformedFoldersAreClearErrors) {
  const fs::path dir = temp_dir("bad");
  EXPECT_CONTAINS(error_of([&] { list_replay(dir / "nope"); }), "no such directory");
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "expected frames/NNNN_left.png");
  fs::create_directories(dir / "frames");
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "holds no frames");
  cv::imwrite((dir / "frames" / "0000_left.png").string(), pattern(0));
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "has no right partner");
  cv::imwrite((dir / "frames" / "0000_right.png").string(), pattern(0));
  std::ofstream(dir / "timestamps.csv") << "frame,t_left_ns,t_right_ns\n0000,12x,13\n";
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "line 2: t_left_ns = '12x'");
  std::ofstream(dir / "timestamps.csv") << "0000,12\n";
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "expected frame,t_left_ns,t_right_ns");
  std::ofstream(dir / "frames" / "0001_left.png") << "not a png";
  std::ofstream(dir / "frames" / "0001_right.png") << "not a png";
  std::ofstream(dir / "timestamps.csv") << "";
  ReplaySource src(dir);
  EXPECT_EQ(src.read(10ms).status, ReadStatus::kFrame);
  const FrameRead broken = src.read(10ms);  // delivered as damaged: the monitor faults on it
  ASSERT_EQ(broken.status, ReadStatus::kFrame);
  EXPECT_CONTAINS(broken.frame.damage, "0001_left.png: cannot decode image");
  fs::remove_all(dir);
}

void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& bytes) {
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()),
             static_cast<std::streamsize>(bytes.size()));
}

std::vector<std::uint8_t> jpeg_of(const cv::Mat& img) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".jpg", img, bytes);
  return bytes;
}

// Issue 14: a JPEG cut short decoded with a warning and a flat grey rest, and the replay delivered
// it as a good frame. Now the pair is delivered (so the monitor can go to FAULT for it) with the
// damage named, and the next intact pair is fine again.
TEST(Replay, ATruncatedJpegFrameIsDeliveredAsDamagedNamingTheFile) {
  const fs::path dir = temp_dir("cut");
  fs::create_directories(dir / "frames");
  for (int i = 0; i < 3; ++i) {
    std::vector<std::uint8_t> left = jpeg_of(pattern(i, {320, 240}));
    if (i == 1) left.resize(left.size() * 3 / 10);
    write_bytes(dir / "frames" / ("000" + std::to_string(i) + "_left.jpg"), left);
    write_bytes(dir / "frames" / ("000" + std::to_string(i) + "_right.jpg"),
                jpeg_of(pattern(10 + i, {320, 240})));
  }
  ReplaySource src(dir);
  FrameRead r = src.read(10ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  EXPECT_EQ(r.frame.damage, "");
  r = src.read(10ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  EXPECT_EQ(r.frame.name, "0001");
  EXPECT_CONTAINS(r.frame.damage, "0001_left.jpg");
  EXPECT_CONTAINS(r.frame.damage, "Premature end of JPEG file");
  EXPECT_TRUE(r.frame.left.empty());
  EXPECT_EQ(r.frame.right.size(), cv::Size(320, 240));  // the intact side is kept
  r = src.read(10ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  EXPECT_EQ(r.frame.damage, "");
  EXPECT_EQ(src.stats().delivered, 3u);
  // A recorder keeps the intact pairs and goes on past a damaged one.
  ReplayRecorder rec(dir / "again");
  StereoFrame damaged;
  damaged.damage = "left camera: frame 1 did not decode";
  EXPECT_EQ(rec.write(damaged), "");
  EXPECT_EQ(rec.write({pattern(0), pattern(1), 0, 0, "", 0, std::nullopt}), "0000");
  EXPECT_EQ(rec.written(), 1u);
  fs::remove_all(dir);
}

// Frames sort by their number, not as text: 9999 before 10000 (a recording over 5.5 minutes at
// 30 fps), and timestamps.csv's frame column matches by number (7 and 0007 are the same frame).
TEST(Replay, FramesSortByNumberAndTimestampsMatchByNumber) {
  const fs::path dir = temp_dir("numbers");
  fs::create_directories(dir / "frames");
  const std::vector<std::string> names = {"9998", "9999", "10000", "10001"};
  for (std::size_t i = 0; i < names.size(); ++i) {
    cv::imwrite((dir / "frames" / (names[i] + "_left.png")).string(), pattern(static_cast<int>(i)));
    cv::imwrite((dir / "frames" / (names[i] + "_right.png")).string(),
                pattern(static_cast<int>(i)));
  }
  std::ofstream(dir / "timestamps.csv") << "frame,t_left_ns,t_right_ns\n"
                                           "9998,1000,1001\n09999,2000,2001\n10000,3000,3001\n"
                                           "10001,4000,4002\n";
  const auto entries = list_replay(dir);
  ASSERT_EQ(entries.size(), 4u);
  for (std::size_t i = 0; i < names.size(); ++i) {
    EXPECT_EQ(entries[i].name, names[i]);
    ASSERT_TRUE(entries[i].t_left_ns) << names[i];
    EXPECT_EQ(*entries[i].t_left_ns, 1000 * static_cast<std::int64_t>(i + 1));
  }
  // A short number in the CSV matches a zero-padded frame name.
  const fs::path small = temp_dir("short_numbers");
  {
    ReplayRecorder rec(small);
    for (int i = 0; i < 8; ++i) rec.write({pattern(i), pattern(i), 0, 0, "", 0, std::nullopt});
  }
  std::ofstream(small / "timestamps.csv") << "frame,t_left_ns,t_right_ns\n"
                                             "0,0,0\n1,100,100\n2,200,200\n3,300,300\n4,400,400\n"
                                             "5,500,500\n6,600,600\n7,700,700\n";
  const auto padded = list_replay(small);
  ASSERT_EQ(padded.size(), 8u);
  EXPECT_EQ(padded[7].name, "0007");
  ASSERT_TRUE(padded[7].t_left_ns);  // before the fix: no match, the replay fell back to 30 fps
  EXPECT_EQ(*padded[7].t_left_ns, 700);
  fs::remove_all(dir);
  fs::remove_all(small);
}

TEST(Replay, ATimestampRowForNoFrameOrAnAmbiguousFrameNameIsAnError) {
  const fs::path dir = temp_dir("orphan_row");
  {
    ReplayRecorder rec(dir);
    for (int i = 0; i < 2; ++i) rec.write({pattern(i), pattern(i), 0, 0, "", 0, std::nullopt});
  }
  std::ofstream(dir / "timestamps.csv") << "frame,t_left_ns,t_right_ns\n0,0,0\n1,10,10\n7,70,70\n";
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }),
                  "timestamps.csv: line 4: frame 7 matches no frame in frames/");
  std::ofstream(dir / "timestamps.csv") << "frame,t_left_ns,t_right_ns\n0,0,0\n0000,10,10\n";
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "line 3: frame 0000 is listed twice");
  std::ofstream(dir / "timestamps.csv") << "frame,t_left_ns,t_right_ns\nx7,0,0\n";
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "line 2: frame = 'x7'");
  // Two files that are the same frame number.
  fs::copy_file(dir / "frames" / "0001_left.png", dir / "frames" / "1_left.png");
  fs::copy_file(dir / "frames" / "0001_right.png", dir / "frames" / "1_right.png");
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "is frame 1, which is also named");
  fs::remove(dir / "frames" / "1_left.png");
  fs::remove(dir / "frames" / "1_right.png");
  // A name that is not a number.
  fs::copy_file(dir / "frames" / "0001_left.png", dir / "frames" / "take_left.png");
  EXPECT_CONTAINS(error_of([&] { list_replay(dir); }), "take_left.png: frame name 'take'");
  fs::remove_all(dir);
}

// A symlink loop in frames/ aborted the program (an uncaught std::filesystem_error, exit 134).
TEST(Replay, ASymlinkLoopInFramesIsAFileError) {
  const fs::path dir = temp_dir("loop");
  {
    ReplayRecorder rec(dir);
    rec.write({pattern(0), pattern(0), 0, 0, "", 0, std::nullopt});
  }
  fs::create_symlink("0001_left.png", dir / "frames" / "0001_left.png.tmp");
  fs::rename(dir / "frames" / "0001_left.png.tmp", dir / "frames" / "0001_left.png");
  // 0001_left.png -> 0001_left.png: a loop of one.
  std::string m;
  try {
    list_replay(dir);
  } catch (const FileError& e) {
    m = e.what();
  } catch (const std::exception& e) {
    FAIL() << "not a FileError: " << e.what();
  }
  EXPECT_CONTAINS(m, "0001_left.png");
  EXPECT_CONTAINS(m, "Too many levels of symbolic links");
  fs::remove_all(dir);
}

TEST(Replay, ReplayRateParsing) {
  EXPECT_EQ(parse_replay_rate("max"), 0);
  EXPECT_EQ(parse_replay_rate("30"), 30);
  EXPECT_CONTAINS(error_of([] { parse_replay_rate("fast"); }), "--replay-rate = fast");
  EXPECT_CONTAINS(error_of([] { parse_replay_rate("-5"); }), "--replay-rate = -5");
  EXPECT_CONTAINS(error_of([] { parse_replay_rate("30fps"); }), "'max' or a frame rate");
}

TEST(Replay, AFixedRateDropsFramesALateReaderMissed) {
  const fs::path dir = temp_dir("rate");
  {
    ReplayRecorder rec(dir);
    for (int i = 0; i < 20; ++i) rec.write({pattern(i), pattern(i), 0, 0, "", 0, std::nullopt});
  }
  ReplayOptions o;
  o.rate_fps = 200;  // 5 ms per frame
  ReplaySource src(dir, o);
  ASSERT_EQ(src.read(100ms).status, ReadStatus::kFrame);       // frame 0 at t0
  std::this_thread::sleep_for(std::chrono::milliseconds(52));  // ~10 periods late
  const FrameRead r = src.read(100ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  const int index = std::stoi(r.frame.name);
  EXPECT_GE(index, 9);  // the newest due frame, not frame 1
  EXPECT_EQ(src.stats().dropped, static_cast<std::uint64_t>(index - 1));
  std::uint64_t frames = 2;
  while (src.read(100ms).status == ReadStatus::kFrame) ++frames;
  EXPECT_EQ(frames + src.stats().dropped, 20u);  // every frame delivered or counted
  fs::remove_all(dir);
}

std::vector<std::uint8_t> mjpeg(const cv::Mat& img) {
  std::vector<std::uint8_t> bytes;
  cv::imencode(".jpg", img, bytes);
  return bytes;
}

std::shared_ptr<FakeV4l2> fake_pair(std::uint32_t format = V4L2_PIX_FMT_MJPEG) {
  auto fake = std::make_shared<FakeV4l2>();
  fake->add("/dev/video0").pixelformat = format;
  fake->add("/dev/video2").pixelformat = format;
  return fake;
}

V4l2PairOptions small_pair(PixelFormat format = PixelFormat::kMjpeg) {
  V4l2PairOptions o;
  o.camera.width = 64;
  o.camera.height = 48;
  o.camera.format = format;
  o.max_skew_ms = 5;
  return o;
}

TEST(V4l2, MissingDeviceFailsWithAClearMessage) {
  // The real kernel path: no camera is attached here.
  const std::string m = error_of([] { V4l2Camera cam("/dev/video97", V4l2Options{}); });
  EXPECT_CONTAINS(m, "/dev/video97");
  EXPECT_CONTAINS(m, "is the camera plugged in?");
  const std::string p =
      error_of([] { V4l2PairSource src("/dev/video98", "/dev/video99", V4l2PairOptions{}); });
  EXPECT_CONTAINS(p, "/dev/video98");
}

TEST(V4l2, RefusedFormatAndNonCaptureDevicesAreNamed) {
  auto fake = fake_pair(V4L2_PIX_FMT_YUYV);
  fake->camera("/dev/video0").width = 64;
  fake->camera("/dev/video0").height = 48;
  V4l2Options o = small_pair().camera;
  const std::string m = error_of([&] { V4l2Camera cam("/dev/video0", o, fake); });
  EXPECT_CONTAINS(m, "asked for 64x48 MJPG, the driver offers 64x48 YUYV");
  fake->camera("/dev/video2").capture = false;
  EXPECT_CONTAINS(error_of([&] { V4l2Camera cam("/dev/video2", o, fake); }),
                  "not a video capture device");
  EXPECT_EQ(fake->open_fds(), 0);  // nothing leaked on failure
}

TEST(V4l2, PairsByNearestTimestampWithinTheSkew) {
  auto fake = fake_pair();
  for (auto* p : {"/dev/video0", "/dev/video2"}) {
    fake->camera(p).width = 64;
    fake->camera(p).height = 48;
  }
  V4l2PairSource src("/dev/video0", "/dev/video2", small_pair(), fake);
  cv::Mat l(48, 64, CV_8UC3), r;  // smooth, so that JPEG keeps it close
  for (int y = 0; y < l.rows; ++y)
    for (int x = 0; x < l.cols; ++x) l.at<cv::Vec3b>(y, x) = cv::Vec3b(4 * x, 5 * y, 128);
  r = l.clone();
  // Left frames at 0, 33, 66 ms; the right misses its first frame and is 2 ms late after.
  fake->push("/dev/video0", {mjpeg(l), 1000 * kMs, 0});
  fake->push("/dev/video0", {mjpeg(l), 1033 * kMs, 1});
  fake->push("/dev/video2", {mjpeg(r), 1035 * kMs, 1});
  fake->push("/dev/video0", {mjpeg(l), 1066 * kMs, 2});
  fake->push("/dev/video2", {mjpeg(r), 1068 * kMs, 2});
  FrameRead a = src.read(50ms);
  ASSERT_EQ(a.status, ReadStatus::kFrame) << a.message;
  EXPECT_EQ(a.frame.t_left_ns, 1033 * kMs);
  EXPECT_EQ(a.frame.t_right_ns, 1035 * kMs);
  EXPECT_EQ(a.frame.left.size(), cv::Size(64, 48));
  EXPECT_LT(cv::norm(a.frame.left, l, cv::NORM_L1) / static_cast<double>(l.total() * 3), 3.0);
  FrameRead b = src.read(50ms);
  ASSERT_EQ(b.status, ReadStatus::kFrame);
  EXPECT_EQ(b.frame.t_left_ns, 1066 * kMs);
  EXPECT_EQ(src.stats().delivered, 2u);
  EXPECT_EQ(src.stats().unpaired, 1u);  // the lonely left frame at 1000 ms
  EXPECT_EQ(src.read(20ms).status, ReadStatus::kTimeout);
  // The driver skipped sequence 3..4 on the right.
  fake->push("/dev/video0", {mjpeg(l), 1166 * kMs, 5});
  fake->push("/dev/video2", {mjpeg(r), 1166 * kMs, 5});
  ASSERT_EQ(src.read(50ms).status, ReadStatus::kFrame);
  EXPECT_EQ(src.stats().driver_dropped, 4u);  // 2 per camera
}

TEST(V4l2, YuyvIsConvertedToBgr) {
  auto fake = fake_pair(V4L2_PIX_FMT_YUYV);
  for (auto* p : {"/dev/video0", "/dev/video2"}) {
    fake->camera(p).width = 64;
    fake->camera(p).height = 48;
  }
  V4l2PairSource src("/dev/video0", "/dev/video2", small_pair(PixelFormat::kYuyv), fake);
  // Mid grey in YUYV: Y = 128, U = V = 128.
  const std::vector<std::uint8_t> grey(64 * 48 * 2, 128);
  fake->push("/dev/video0", {grey, 5 * kMs, 0});
  fake->push("/dev/video2", {grey, 5 * kMs, 0});
  const FrameRead r = src.read(50ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame);
  const cv::Scalar mean = cv::mean(r.frame.left);
  EXPECT_NEAR(mean[0], 128, 3);
  EXPECT_NEAR(mean[2], 128, 3);
}

TEST(V4l2, AnUnpluggedCameraIsReportedAsLost) {
  auto fake = fake_pair();
  for (auto* p : {"/dev/video0", "/dev/video2"}) {
    fake->camera(p).width = 64;
    fake->camera(p).height = 48;
  }
  V4l2PairSource src("/dev/video0", "/dev/video2", small_pair(), fake);
  fake->camera("/dev/video2").unplugged = true;
  const FrameRead r = src.read(50ms);
  EXPECT_EQ(r.status, ReadStatus::kLost);
  EXPECT_CONTAINS(r.message, "right camera /dev/video2");
}

TEST(V4l2, CorruptMjpegIsADamagedImageAndCounted) {
  auto fake = fake_pair();
  for (auto* p : {"/dev/video0", "/dev/video2"}) {
    fake->camera(p).width = 64;
    fake->camera(p).height = 48;
  }
  V4l2Camera cam("/dev/video0", small_pair().camera, fake);
  fake->push("/dev/video0", {{0xff, 0xd8, 0x00, 0x01}, 1, 0});
  const auto g = cam.grab();
  EXPECT_EQ(g.status, V4l2Camera::Grab::kImage);
  EXPECT_TRUE(g.image.bgr.empty());
  EXPECT_CONTAINS(g.image.damage, "/dev/video0: frame 0 did not decode");
  EXPECT_EQ(cam.decode_failures(), 1u);
  EXPECT_EQ(cam.grab().status, V4l2Camera::Grab::kNone);  // nothing more
}

// A buffer the driver flags as damaged (V4L2_BUF_FLAG_ERROR: a USB transfer lost part of it) and a
// corrupt or truncated MJPEG were skipped silently; now each is a damaged pair, so that the
// monitor goes to FAULT for it. The partner frame of the other camera goes with it.
TEST(V4l2, AFlaggedOrCorruptBufferIsADamagedPair) {
  auto fake = fake_pair();
  for (auto* p : {"/dev/video0", "/dev/video2"}) {
    fake->camera(p).width = 64;
    fake->camera(p).height = 48;
  }
  V4l2PairSource src("/dev/video0", "/dev/video2", small_pair(), fake);
  const cv::Mat img = pattern(3);
  fake->push("/dev/video2", {mjpeg(img), 1000 * kMs, 0});
  fake->push("/dev/video0", {mjpeg(img), 1001 * kMs, 0, V4L2_BUF_FLAG_ERROR});
  FrameRead r = src.read(50ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame) << r.message;
  EXPECT_CONTAINS(r.frame.damage,
                  "left camera /dev/video0: frame 0 flagged as damaged by the driver");
  EXPECT_TRUE(r.frame.left.empty());
  // A truncated MJPEG on the right.
  std::vector<std::uint8_t> cut = mjpeg(img);
  cut.resize(cut.size() * 3 / 10);
  fake->push("/dev/video0", {mjpeg(img), 1033 * kMs, 1});
  fake->push("/dev/video2", {cut, 1034 * kMs, 1});
  r = src.read(50ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame) << r.message;
  EXPECT_CONTAINS(r.frame.damage, "right camera /dev/video2: frame 1 did not decode");
  EXPECT_CONTAINS(r.frame.damage, "Premature end of JPEG file");
  // Then an intact pair: nothing left over from the damaged ones.
  fake->push("/dev/video0", {mjpeg(img), 1066 * kMs, 2});
  fake->push("/dev/video2", {mjpeg(img), 1067 * kMs, 2});
  r = src.read(50ms);
  ASSERT_EQ(r.status, ReadStatus::kFrame) << r.message;
  EXPECT_EQ(r.frame.damage, "");
  EXPECT_EQ(r.frame.t_left_ns, 1066 * kMs);
  EXPECT_EQ(src.stats().delivered, 3u);
  EXPECT_EQ(src.stats().unpaired, 0u);
  EXPECT_EQ(src.read(20ms).status, ReadStatus::kTimeout);
}

}  // namespace
}  // namespace headloc
