#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <functional>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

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

// A photo-like test image: smooth gradients with edges and some noise, as a camera gives.
cv::Mat photo(cv::Size size = {320, 240}) {
  cv::Mat img(size, CV_8UC3);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      img.at<cv::Vec3b>(y, x) =
          cv::Vec3b(static_cast<std::uint8_t>(x * 255 / img.cols),
                    static_cast<std::uint8_t>(y * 255 / img.rows),
                    static_cast<std::uint8_t>((x / 16 + y / 16) % 2 ? 200 : 60));
  cv::Mat noise(size, CV_8UC3);
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 24);
  return img + noise;
}

std::vector<std::uint8_t> encode(const cv::Mat& img, const std::string& ext) {
  std::vector<std::uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(ext, img, bytes));
  return bytes;
}

std::vector<std::uint8_t> truncated(std::vector<std::uint8_t> bytes, double share) {
  bytes.resize(static_cast<std::size_t>(static_cast<double>(bytes.size()) * share));
  return bytes;
}

void write_bytes(const fs::path& p, const std::vector<std::uint8_t>& bytes) {
  std::ofstream(p, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()),
             static_cast<std::streamsize>(bytes.size()));
}

TEST(ImageDecode, AnIntactJpegAndPngDecode) {
  const cv::Mat img = photo();
  const DecodedImage jpg = decode_image(encode(img, ".jpg"), ImageMode::kColor);
  ASSERT_TRUE(jpg.error.empty()) << jpg.error;
  EXPECT_EQ(jpg.image.size(), img.size());
  EXPECT_LT(cv::norm(jpg.image, img, cv::NORM_L1) / static_cast<double>(img.total() * 3), 8.0);
  const DecodedImage png = decode_image(encode(img, ".png"), ImageMode::kColor);
  ASSERT_TRUE(png.error.empty()) << png.error;
  EXPECT_EQ(cv::norm(png.image, img, cv::NORM_INF), 0.0);
  EXPECT_EQ(decode_image(encode(img, ".jpg"), ImageMode::kGray).image.type(), CV_8UC1);
  // Progressive JPEG (several scans): intact passes, cut short fails.
  std::vector<std::uint8_t> progressive;
  ASSERT_TRUE(cv::imencode(".jpg", img, progressive, {cv::IMWRITE_JPEG_PROGRESSIVE, 1}));
  EXPECT_EQ(decode_image(progressive, ImageMode::kColor).error, "");
  progressive.resize(progressive.size() * 6 / 10);
  EXPECT_NE(decode_image(progressive, ImageMode::kColor).error, "");
}

// The attack of issue 14: a JPEG cut short decodes "successfully" in libjpeg and OpenCV (a warning,
// and the rest of the frame flat grey). Every cut must be an error.
TEST(ImageDecode, TruncatedJpegIsAnError) {
  const std::vector<std::uint8_t> jpg = encode(photo({640, 480}), ".jpg");
  for (const double share : {0.3, 0.6, 0.9, 0.99}) {
    const DecodedImage d = decode_image(truncated(jpg, share), ImageMode::kColor);
    EXPECT_TRUE(d.image.empty()) << "cut to " << share;
    EXPECT_NE(d.error.find("Premature end of JPEG file"), std::string::npos)
        << "cut to " << share << ": " << d.error;
  }
}

TEST(ImageDecode, CorruptJpegDataIsAnError) {
  const std::vector<std::uint8_t> jpg = encode(photo({640, 480}), ".jpg");
  cv::RNG rng(11);
  for (int trial = 0; trial < 10; ++trial) {
    std::vector<std::uint8_t> bad = jpg;
    // A run of garbage in the middle of the entropy-coded data, as a damaged USB transfer gives.
    const std::size_t at = bad.size() / 3 + static_cast<std::size_t>(rng.uniform(0, 1000));
    for (std::size_t i = at; i < at + 64; ++i)
      bad[i] = static_cast<std::uint8_t>(rng.uniform(0, 256));
    const DecodedImage d = decode_image(bad, ImageMode::kColor);
    EXPECT_TRUE(d.image.empty()) << "trial " << trial;
    EXPECT_NE(d.error.find("JPEG"), std::string::npos) << d.error;
  }
}

TEST(ImageDecode, TruncatedOrCorruptPngIsAnError) {
  const std::vector<std::uint8_t> png = encode(photo(), ".png");
  for (const double share : {0.3, 0.6, 0.9})
    EXPECT_FALSE(decode_image(truncated(png, share), ImageMode::kColor).error.empty()) << share;
  std::vector<std::uint8_t> bad = png;
  bad[bad.size() / 2] ^= 0x5a;  // the CRC of the chunk no longer matches
  EXPECT_FALSE(decode_image(bad, ImageMode::kColor).error.empty());
}

TEST(ImageIo, ATruncatedJpegFileIsAFileErrorNamingTheDamage) {
  const fs::path dir = fs::temp_directory_path() / "headloc_image_io_cut";
  fs::create_directories(dir);
  write_bytes(dir / "cut.jpg", truncated(encode(photo(), ".jpg"), 0.3));
  const std::string m = message([&] { load_image(dir / "cut.jpg", ImageMode::kColor); });
  EXPECT_NE(m.find("cut.jpg: cannot decode image"), std::string::npos) << m;
  EXPECT_NE(m.find("Premature end of JPEG file"), std::string::npos) << m;
  write_bytes(dir / "cut.png", truncated(encode(photo(), ".png"), 0.6));
  EXPECT_NE(message([&] { load_image(dir / "cut.png"); }).find("cannot decode image"),
            std::string::npos);
  fs::remove_all(dir);
}

// Every JPEG bundled in data/ (photos from the web among them) passes the strict decoder, so the
// strictness refuses none of the project's own data. PNG decoding did not change.
TEST(ImageIo, EveryBundledJpegDecodes) {
  int images = 0;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(HEADLOC_SOURCE_DIR) / "data")) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    if (ext != ".jpg" && ext != ".jpeg") continue;
    EXPECT_EQ(message([&] { load_image(e.path()); }), "") << e.path();
    ++images;
  }
  EXPECT_GT(images, 150);
}

}  // namespace
}  // namespace headloc
