// The rig file: write/read round trip, and every malformed file a clear error naming key and value.
#include <filesystem>
#include <fstream>
#include <functional>
#include <regex>
#include <string>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

class RigFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("headloc_rig_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
         "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path path(const std::string& name) const { return dir_ / name; }

  // Writes a valid rig, then replaces the first line matching `key:` and the lines of its matrix
  // (if any) with replacement, returning the error message read_rig gives.
  std::string error_after_edit(const std::string& key, const std::string& replacement) {
    const fs::path p = path("rig.yml");
    write_rig(make_rectified_rig({640, 480}, 500, {320, 240}, 0.12), p);
    std::ifstream in(p);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::regex entry("\n" + key + ":[^\n]*(\n   [^\n]*)*");
    text = std::regex_replace(text, entry, replacement.empty() ? "" : "\n" + replacement,
                              std::regex_constants::format_first_only);
    std::ofstream(p) << text;
    try {
      read_rig(p);
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  }

  fs::path dir_;
};

TEST_F(RigFile, RoundTrip) {
  Rig rig = make_rectified_rig({640, 480}, 512.5, {319.5, 241.25}, 0.1234);
  rig.rms = 0.21;
  rig.floor_plane = cv::Vec4d(0, -0.8, -0.6, 2.5);
  rig.camera_height = 2.5;
  write_rig(rig, path("rig.yml"));
  const Rig back = read_rig(path("rig.yml"));
  EXPECT_EQ(back.image_size, rig.image_size);
  EXPECT_EQ(cv::norm(cv::Mat(back.P2), cv::Mat(rig.P2), cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(cv::Mat(back.Q), cv::Mat(rig.Q), cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(back.D1, rig.D1, cv::NORM_INF), 0.0);
  EXPECT_DOUBLE_EQ(back.rms, 0.21);
  EXPECT_DOUBLE_EQ(back.baseline_m(), 0.1234);
  EXPECT_DOUBLE_EQ(back.focal_px(), 512.5);
  ASSERT_TRUE(back.floor_plane.has_value());
  EXPECT_DOUBLE_EQ((*back.floor_plane)[3], 2.5);
  EXPECT_DOUBLE_EQ(*back.camera_height, 2.5);
  // Written atomically: no temporary left behind.
  int files = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir_)) ++files;
  EXPECT_EQ(files, 1);
}

TEST_F(RigFile, MalformedFilesNameTheKey) {
  EXPECT_NE(error_after_edit("K1", "").find("missing key 'K1'"), std::string::npos);
  EXPECT_NE(
      error_after_edit("image_width", "image_width: wide").find("'image_width' must be an integer"),
      std::string::npos);
  EXPECT_NE(error_after_edit(
                "T", "T: !!opencv-matrix\n   rows: 2\n   cols: 1\n   dt: d\n   data: [ 1., 2. ]")
                .find("'T' must be 3x1, got 2x1"),
            std::string::npos);
  EXPECT_NE(error_after_edit("R",
                             "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2., "
                             "0., 0., 0., 1., 0., 0., 0., 1. ]")
                .find("R is not a rotation"),
            std::string::npos);
  EXPECT_NE(error_after_edit("K2",
                             "K2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ "
                             "-5., 0., 3., 0., 5., 3., 0., 0., 1. ]")
                .find("K2 must be"),
            std::string::npos);
  EXPECT_NE(
      error_after_edit(
          "D1", "D1: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n   data: [ 0., 0., 0. ]")
          .find("D1 must hold 4, 5, 8, 12 or 14"),
      std::string::npos);
  EXPECT_NE(error_after_edit("rms", "rms: .nan").find("rms"), std::string::npos);
  EXPECT_NE(
      error_after_edit("image_height", "image_height: -3").find("image size must be positive"),
      std::string::npos);
}

TEST_F(RigFile, MissingAndForeignFiles) {
  try {
    read_rig(path("nope.yml"));
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.yml: no such rig file"), std::string::npos);
  }
  std::ofstream(path("garbage.yml")) << "\x01\x02 this is not yaml: [";
  EXPECT_THROW(read_rig(path("garbage.yml")), FileError);
  std::ofstream(path("empty.yml")) << "%YAML:1.0\n---\n";
  EXPECT_THROW(read_rig(path("empty.yml")), FileError);
}

TEST_F(RigFile, WriteRefusesAnInvalidRigAndKeepsTheOldFile) {
  const Rig good = make_rectified_rig({640, 480}, 500, {320, 240}, 0.12);
  write_rig(good, path("rig.yml"));
  Rig bad = good;
  bad.K1(0, 0) = -1;
  EXPECT_THROW(write_rig(bad, path("rig.yml")), Error);
  EXPECT_DOUBLE_EQ(read_rig(path("rig.yml")).K1(0, 0), 500.0);
  EXPECT_THROW(write_rig(good, path("no/such/folder/rig.yml")), FileError);
}

TEST(Rig, RequireImageSizeNamesBothSizes) {
  const Rig rig = make_rectified_rig({640, 480}, 500, {320, 240}, 0.12);
  try {
    require_image_size(rig, {320, 240}, "left.png");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "the rig is for 640x480 images, left.png is 320x240");
  }
}

}  // namespace
}  // namespace headloc
