#include <filesystem>
#include <fstream>
#include <functional>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

std::string message(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(ImageIo, ClearErrorsForMissingFoldersAndGarbage) {
  const fs::path dir = fs::temp_directory_path() / "headloc_image_io_test";
  fs::create_directories(dir);
  EXPECT_NE(message([&] { load_image(dir / "none.png"); }).find("none.png: no such image file"),
            std::string::npos);
  EXPECT_NE(message([&] { load_image(dir); }).find("is a folder"), std::string::npos);
  std::ofstream(dir / "junk.png") << "not a png at all";
  EXPECT_NE(message([&] { load_image(dir / "junk.png"); }).find("cannot decode image"),
            std::string::npos);
  std::ofstream(dir / "empty.png");
  EXPECT_NE(message([&] { load_image(dir / "empty.png"); }).find("cannot decode"),
            std::string::npos);
  fs::remove_all(dir);
}

TEST(ImageIo, SaveLoadRoundTripAndModes) {
  const fs::path p = fs::temp_directory_path() / "headloc_image_io_rt.png";
  cv::Mat bgr(4, 6, CV_8UC3, cv::Scalar(10, 20, 30));
  save_image(p, bgr);
  const cv::Mat back = load_image(p);
  EXPECT_EQ(back.type(), CV_8UC3);
  EXPECT_EQ(cv::norm(back, bgr, cv::NORM_INF), 0.0);
  EXPECT_EQ(load_image(p, ImageMode::kGray).type(), CV_8UC1);
  EXPECT_NE(message([&] { save_image(p, cv::Mat()); }).find("empty image"), std::string::npos);
  EXPECT_NE(message([&] {
              save_image(fs::temp_directory_path() / "x.unknownext", bgr);
            }).find("cannot write image"),
            std::string::npos);
  fs::remove(p);
}

TEST(ImageIo, SameShapeNamesBoth) {
  EXPECT_EQ(
      message([] { require_same_shape(cv::Mat(4, 6, CV_8UC3), cv::Mat(4, 6, CV_8UC1), "pair"); }),
      "pair: left is 6x4 BGR, right is 6x4 grey (they must match)");
}

}  // namespace
}  // namespace headloc
