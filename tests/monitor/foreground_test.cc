#include "headloc/monitor/foreground.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
constexpr float kInf = std::numeric_limits<float>::infinity();

fs::path temp_dir() {
  const fs::path p = fs::temp_directory_path() / ("headloc_fg_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

TEST(BackgroundLearner, MedianPerSampleAndUnknownWhereRarelyValid) {
  PresenceOptions o;
  o.stride = 2;
  BackgroundLearner l(o);
  for (float v : {10.f, 30.f, 20.f}) {
    cv::Mat d(4, 4, CV_32F, cv::Scalar(v));
    d.at<float>(0, 2) = v == 10.f ? 5.f : kInf;  // valid in 1 of 3 frames
    l.add(d);
  }
  const BackgroundModel m = l.finish();
  ASSERT_EQ(m.disparity.size(), cv::Size(2, 2));
  EXPECT_EQ(m.disparity.at<float>(0, 0), 20.f);
  EXPECT_EQ(m.disparity.at<float>(0, 1), kInf);
  EXPECT_EQ(m.frames, 3);
  EXPECT_THROW(l.add(cv::Mat(5, 4, CV_32F, cv::Scalar(1))), Error);
  EXPECT_THROW(BackgroundLearner(o).finish(), Error);
}

TEST(Background, FileRoundTripAndMalformedFiles) {
  const fs::path dir = temp_dir();
  BackgroundModel m;
  m.image_size = {9, 5};
  m.stride = 4;
  m.frames = 7;
  m.disparity = cv::Mat(2, 3, CV_32F, cv::Scalar(12.5f));
  m.disparity.at<float>(1, 2) = kInf;
  write_background(m, dir / "bg.yml");
  const BackgroundModel r = read_background(dir / "bg.yml");
  EXPECT_EQ(r.image_size, m.image_size);
  EXPECT_EQ(r.stride, 4);
  EXPECT_EQ(r.frames, 7);
  EXPECT_EQ(r.disparity.at<float>(0, 0), 12.5f);
  EXPECT_EQ(r.disparity.at<float>(1, 2), kInf);
  auto message = [&](const std::string& text) {
    std::ofstream(dir / "bad.yml") << text;
    try {
      read_background(dir / "bad.yml");
    } catch (const FileError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message("%YAML:1.0\nimage_width: 9\n").find("'image_height'"), std::string::npos);
  EXPECT_NE(message("%YAML:1.0\nimage_width: 9\nimage_height: 5\nstride: 4\nframes: 1\n")
                .find("'disparity' must be a 2x3"),
            std::string::npos);
  EXPECT_NE(message("not: [yaml").find("bad.yml"), std::string::npos);
  EXPECT_NE(message("").find("bad.yml"), std::string::npos);
  try {
    read_background(dir / "none.yml");
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("--learn-background"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

// A box of points standing on the floor in front of a flat background wall.
TEST(Foreground, APersonSizedColumnIsOneBlobWithItsVolume) {
  const Rig rig = make_rectified_rig({320, 240}, 240, {160, 120}, 0.12);
  // Camera looking horizontally, floor 1.5 m below (y down): n = (0, -1, 0), d = 1.5.
  const cv::Vec4d floor(0, -1, 0, 1.5);
  const double f = 240, b = 0.12;
  auto disparity_at = [&](double z) { return static_cast<float>(f * b / z); };
  cv::Mat bg_d(240, 320, CV_32F, cv::Scalar(disparity_at(6.0)));  // wall at 6 m
  PresenceOptions o;
  BackgroundLearner l(o);
  l.add(bg_d);
  const BackgroundModel bg = l.finish();
  // A 0.5 m wide, 1.8 m tall slab at z = 3 m standing on the floor: columns 120..160 at 3 m
  // project 0.5 m; rows from the floor (y = 1.5) up to y = -0.3.
  cv::Mat d = bg_d.clone();
  const int u0 = static_cast<int>(160 - 0.25 * f / 3), u1 = static_cast<int>(160 + 0.25 * f / 3);
  const int v0 = static_cast<int>(120 - 0.3 * f / 3), v1 = static_cast<int>(120 + 1.5 * f / 3);
  d(cv::Rect(u0, v0, u1 - u0, std::min(v1, 240) - v0)).setTo(disparity_at(3.0));
  const cv::Vec3d hazard(0, 0.5, 4.0);
  const ForegroundResult r = find_foreground(d, bg, rig.Q, floor, hazard, o);
  ASSERT_EQ(r.blobs.size(), 1u);
  const ForegroundBlob& blob = r.blobs[0];
  // The slab's floor footprint is 0.5 m x one cell deep; its height above the floor is
  // 1.5 + 0.3 = 1.8 m minus the ignored bottom min_height. Volume ~ 0.5 * 0.1 * 1.8.
  constexpr double kVolumeTol = 0.03;  // m^3: cell quantisation of the footprint
  EXPECT_NEAR(blob.volume_m3, 0.5 * o.cell_m * 1.8, kVolumeTol);
  EXPECT_NEAR(blob.max_height_m, 1.8, 0.05);
  EXPECT_NEAR(blob.nearest_distance_m, 1.0, 0.05);  // z 3 vs hazard at z 4 (floor distance)
  // An empty frame has no foreground.
  EXPECT_TRUE(find_foreground(bg_d, bg, rig.Q, floor, hazard, o).blobs.empty());
  EXPECT_THROW(find_foreground(cv::Mat(10, 10, CV_32F), bg, rig.Q, floor, hazard, o), Error);
}

TEST(PresenceOptions, ValidateNamesTheField) {
  PresenceOptions o;
  o.max_height_m = 0.1;
  try {
    o.validate();
    FAIL();
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("presence.max_height_m = 0.1"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace headloc
