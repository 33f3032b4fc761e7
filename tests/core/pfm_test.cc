#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/core/pfm.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;

fs::path temp(const std::string& name) {
  static const fs::path dir = test::process_temp_dir("headloc_pfm");
  return dir / name;
}

std::string error_reading(const std::string& bytes) {
  const fs::path p = temp("bad.pfm");
  std::ofstream(p, std::ios::binary) << bytes;
  try {
    read_pfm(p);
  } catch (const FileError& e) {
    fs::remove(p);
    return e.what();
  }
  fs::remove(p);
  return "";
}

TEST(Pfm, RoundTripKeepsEveryBitAndTheRowOrder) {
  cv::Mat d(7, 5, CV_32FC1);
  for (int y = 0; y < d.rows; ++y)
    for (int x = 0; x < d.cols; ++x) d.at<float>(y, x) = static_cast<float>(y * 10 + x) + 0.25f;
  d.at<float>(0, 0) = std::numeric_limits<float>::infinity();
  write_pfm(temp("a.pfm"), d);
  const cv::Mat back = read_pfm(temp("a.pfm"));
  ASSERT_EQ(back.size(), d.size());
  EXPECT_TRUE(std::isinf(back.at<float>(0, 0)));
  EXPECT_EQ(back.at<float>(6, 4), 64.25f);
  EXPECT_EQ(back.at<float>(1, 0), 10.25f);
  // The file stores rows bottom to top: the first float after the header is the last row's.
  std::ifstream in(temp("a.pfm"), std::ios::binary);
  std::string magic, size, scale;
  std::getline(in, magic);
  std::getline(in, size);
  std::getline(in, scale);
  EXPECT_EQ(magic, "Pf");
  EXPECT_EQ(size, "5 7");
  EXPECT_EQ(scale, "-1");
  float first;
  in.read(reinterpret_cast<char*>(&first), 4);
  EXPECT_EQ(first, 60.25f);
  fs::remove(temp("a.pfm"));
}

TEST(Pfm, ReadsTheShippedMiddleburyFile) {
  const cv::Mat gt =
      read_pfm(std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury/motorcycle/disp0_derived.pfm");
  EXPECT_EQ(gt.cols, 741);
  EXPECT_EQ(gt.rows, 500);
  double max_finite = 0;
  for (int y = 0; y < gt.rows; ++y)
    for (int x = 0; x < gt.cols; ++x)
      if (std::isfinite(gt.at<float>(y, x)))
        max_finite = std::max(max_finite, static_cast<double>(gt.at<float>(y, x)));
  EXPECT_NEAR(max_finite, 59.91, 0.01);  // scenes.csv: max_gt_disp_px
}

TEST(Pfm, MalformedFilesAreClearErrors) {
  EXPECT_NE(error_reading("P5\n2 2\n255\n").find("not a PFM file"), std::string::npos);
  EXPECT_NE(error_reading("Pf\n2 x\n-1\n").find("bad PFM header"), std::string::npos);
  EXPECT_NE(error_reading("Pf\n0 2\n-1\n").find("bad PFM size 0x2"), std::string::npos);
  EXPECT_NE(error_reading("Pf\n99999999 2\n-1\n").find("bad PFM size"), std::string::npos);
  EXPECT_NE(error_reading("Pf\n2 2\n0\n").find("bad PFM scale"), std::string::npos);
  EXPECT_NE(error_reading("Pf\n2 2\n-1\n\x01\x02\x03\x04\x05\x06").find("truncated PFM"),
            std::string::npos);
  EXPECT_NE(error_reading("").find("not a PFM file"), std::string::npos);
  try {
    read_pfm(temp("missing.pfm"));
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos);
  }
}

TEST(Pfm, ReadsBigEndian) {
  const fs::path p = temp("be.pfm");
  {
    std::ofstream out(p, std::ios::binary);
    out << "Pf\n1 1\n1.0\n";
    const unsigned char be_two[4] = {0x40, 0x00, 0x00, 0x00};  // 2.0f big-endian
    out.write(reinterpret_cast<const char*>(be_two), 4);
  }
  EXPECT_EQ(read_pfm(p).at<float>(0, 0), 2.0f);
  fs::remove(p);
}

TEST(Pfm, WriteRejectsOtherTypes) {
  EXPECT_THROW(write_pfm(temp("x.pfm"), cv::Mat(2, 2, CV_8UC1)), Error);
}

}  // namespace
}  // namespace headloc
