// Training inputs: pairing, mask checks (every bad input names its file), rects files and pixel
// tables (read-back and malformed input).
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_training.h"
#include "test_util.h"

namespace headloc {
namespace {

using skin_test::message;
using skin_test::random_bgr;
using skin_test::TempDir;
namespace fs = std::filesystem;

// Writes photo STEM.png and mask (square of skin) into dir/images and dir/masks.
void make_pair(const TempDir& dir, const std::string& stem, const std::string& mask_name,
               cv::Size size = {40, 30}) {
  fs::create_directories(dir / "images");
  fs::create_directories(dir / "masks");
  save_image(dir / "images" / (stem + ".png"), random_bgr(size.height, size.width, 1));
  cv::Mat mask(size, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(5, 5, 10, 10)).setTo(255);
  save_image(dir / "masks" / mask_name, mask);
}

TEST(SkinPairs, PairsByStemWithEitherMaskName) {
  TempDir dir("pairs");
  make_pair(dir, "a", "a.png");
  make_pair(dir, "b", "b_gt.png");
  make_pair(dir, "c", "other.png");
  const SkinPairing p = pair_skin_photos({dir / "images"}, {dir / "masks"});
  ASSERT_EQ(p.pairs.size(), 2u);
  EXPECT_EQ(p.pairs[0].stem, "a");
  EXPECT_EQ(p.pairs[0].mask.filename(), "a.png");
  EXPECT_EQ(p.pairs[1].mask.filename(), "b_gt.png");
  ASSERT_EQ(p.unpaired.size(), 1u);
  EXPECT_EQ(p.unpaired[0].filename(), "c.png");
  EXPECT_MESSAGE_HAS([&] { pair_skin_photos({dir / "none"}, {dir / "masks"}); },
                     "none: no such folder (--images)");
  EXPECT_MESSAGE_HAS([&] { pair_skin_photos({dir / "images"}, {dir / "nomask"}); },
                     "nomask: no such folder (--masks)");
  fs::create_directories(dir / "empty");
  EXPECT_MESSAGE_HAS([&] { pair_skin_photos({dir / "empty"}, {dir / "masks"}); }, "holds no photo");
}

TEST(SkinPairs, MasksBesideThePhotosAreNotPhotos) {
  TempDir dir("pairs_same");
  save_image(dir / "x.jpg", random_bgr(20, 20, 2));
  save_image(dir / "x_gt.png", cv::Mat(20, 20, CV_8UC1, cv::Scalar(255)));
  const SkinPairing p = pair_skin_photos({dir.path()}, {dir.path()});
  ASSERT_EQ(p.pairs.size(), 1u);
  EXPECT_EQ(p.pairs[0].mask.filename(), "x_gt.png");
  EXPECT_TRUE(p.unpaired.empty());
}

TEST(SkinPhotoLoading, BadPairsAreClearErrorsNamingTheFile) {
  TempDir dir("bad_pairs");
  const SkinMaskOptions o;
  save_image(dir / "photo.png", random_bgr(30, 40, 3));
  const fs::path photo = dir / "photo.png";
  // Mask of another size.
  save_image(dir / "small.png", cv::Mat(10, 10, CV_8UC1, cv::Scalar(255)));
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"photo", photo, dir / "small.png", 0}, o);
      },
      (dir / "small.png").string() + ": mask is 10x10");
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"photo", photo, dir / "small.png", 0}, o);
      },
      "expected the same size");
  // A grey (not black and white) mask: a photo given as a mask.
  cv::Mat grey(30, 40, CV_8UC1);
  cv::randu(grey, 0, 256);
  save_image(dir / "grey.png", grey);
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"photo", photo, dir / "grey.png", 0}, o);
      },
      "grey.png: not a black-and-white mask");
  // A colour mask (channels differ).
  cv::Mat colour(30, 40, CV_8UC3, cv::Scalar(255, 0, 0));
  save_image(dir / "colour.png", colour);
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"photo", photo, dir / "colour.png", 0}, o);
      },
      "colour.png: not a black-and-white mask");
  // No skin pixel at all.
  save_image(dir / "black.png", cv::Mat(30, 40, CV_8UC1, cv::Scalar(0)));
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"photo", photo, dir / "black.png", 0}, o);
      },
      "black.png: mask has no skin pixel");
  // An unreadable photo.
  std::ofstream(dir / "broken.jpg") << "this is no jpeg";
  save_image(dir / "ok.png", cv::Mat(30, 40, CV_8UC1, cv::Scalar(255)));
  EXPECT_MESSAGE_HAS(
      [&] {
        load_skin_photo({"broken", dir / "broken.jpg", dir / "ok.png", 0}, o);
      },
      "broken.jpg");
  // A few anti-aliased edge pixels are tolerated (thresholded at 128).
  cv::Mat soft(30, 40, CV_8UC1, cv::Scalar(0));
  soft(cv::Rect(0, 0, 20, 30)).setTo(255);
  soft.at<uint8_t>(3, 20) = 100;
  soft.at<uint8_t>(4, 20) = 200;
  save_image(dir / "soft.png", soft);
  const SkinPhoto p = load_skin_photo({"photo", photo, dir / "soft.png", 0}, o);
  EXPECT_EQ(cv::countNonZero(p.skin), 20 * 30 + 1);
  // An RGBA mask as the Pratheepan set ships: white RGB = skin.
  cv::Mat rgba(30, 40, CV_8UC4, cv::Scalar(0, 0, 0, 255));
  rgba(cv::Rect(0, 0, 10, 10)).setTo(cv::Scalar(255, 255, 255, 255));
  cv::imwrite((dir / "rgba.png").string(), rgba);
  EXPECT_EQ(cv::countNonZero(load_skin_photo({"photo", photo, dir / "rgba.png", 0}, o).skin), 100);
}

TEST(SkinPhotoLoading, TheRepositoryMasksAllLoad) {
  const fs::path d = fs::path(HEADLOC_SOURCE_DIR) / "data" / "skin";
  const SkinPairing p =
      pair_skin_photos({d / "ecu-sample" / "images", d / "pratheepan" / "FacePhoto",
                        d / "pratheepan" / "FamilyPhoto"},
                       {d / "ecu-sample" / "masks", d / "pratheepan" / "GroundT_FacePhoto",
                        d / "pratheepan" / "GroundT_FamilyPhoto"});
  EXPECT_EQ(p.pairs.size(), 60u);
  EXPECT_TRUE(p.unpaired.empty());
  for (const SkinPhotoPair& pair : p.pairs) EXPECT_NO_THROW(load_skin_photo(pair)) << pair.mask;
}

TEST(SkinRects, ReadBack) {
  TempDir dir("rects_rt");
  fs::create_directories(dir / "img");
  const std::vector<SkinRect> rects = {
      {dir / "img" / "a.png", cv::Rect(1, 2, 3, 4), true, 0},
      {dir / "b.jpg", cv::Rect(0, 0, 100, 50), false, 0},
  };
  write_skin_rects(rects, dir / "r.txt");
  const std::vector<SkinRect> back = read_skin_rects(dir / "r.txt");
  ASSERT_EQ(back.size(), rects.size());
  for (size_t i = 0; i < rects.size(); ++i) {
    EXPECT_EQ(back[i].image.lexically_normal(), rects[i].image.lexically_normal());
    EXPECT_EQ(back[i].rect, rects[i].rect);
    EXPECT_EQ(back[i].skin, rects[i].skin);
  }
}

TEST(SkinRects, MalformedLinesNameFileAndLine) {
  TempDir dir("rects_bad");
  const fs::path p = dir / "r.txt";
  struct Case {
    std::string text, expected;
  };
  const std::vector<Case> cases = {
      {"a.png 1 2 3\n", ":1: expected `IMAGE X Y WIDTH HEIGHT [skin|nonskin]`, got 4 fields"},
      {"# comment\n\na.png 1 2 x 4\n", ":3: field 4 = 'x': expected an integer"},
      {"a.png 1 2 3 4 skin\na.png -1 2 3 4\n", ":2: rectangle -1 2 3 4"},
      {"a.png 1 2 0 4\n", "WIDTH, HEIGHT > 0"},
      {"a.png 1 2 3 4 face\n", "label 'face': expected skin or nonskin"},
      {"a.png 1 2 3 4 skin extra\n", "got 7 fields"},
      {"# only a comment\n", "holds no rectangle"},
      {"a.png 1.5 2 3 4\n", "field 2 = '1.5'"},
  };
  for (const Case& c : cases) {
    std::ofstream(p) << c.text;
    const std::string msg = message([&] { read_skin_rects(p); });
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "'" << c.text << "': " << msg;
    EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
  }
  EXPECT_MESSAGE_HAS([&] { read_skin_rects(dir / "none.txt"); }, "cannot open the rects file");
}

TEST(SkinPixelTable, ReadBackAndTheUciSubset) {
  TempDir dir("pixels_rt");
  SkinPixelTable t;
  t.bgr = {{0, 0, 0}, {255, 128, 7}, {1, 2, 3}};
  t.skin = {1, 0, 1};
  write_skin_pixel_table(t, dir / "p.txt");
  const SkinPixelTable back = read_skin_pixel_table(dir / "p.txt");
  EXPECT_EQ(back.bgr, t.bgr);
  EXPECT_EQ(back.skin, t.skin);
  // The shipped subset (CRLF, tabs), with the counts its SOURCE.txt states.
  const SkinPixelTable uci = read_skin_pixel_table(fs::path(HEADLOC_SOURCE_DIR) / "data" / "skin" /
                                                   "uci-pixels" / "Skin_NonSkin_dev_every5th.txt");
  EXPECT_EQ(uci.bgr.size(), 33620u);
  EXPECT_EQ(std::count(uci.skin.begin(), uci.skin.end(), 1), 6828);
}

TEST(SkinPixelTable, MalformedRowsNameFileAndLine) {
  TempDir dir("pixels_bad");
  const fs::path p = dir / "p.txt";
  struct Case {
    std::string text, expected;
  };
  const std::vector<Case> cases = {
      {"r,g,b,skin\n1 2 3 1\n", ":1: field 1 = 'r': expected an integer"},
      {"1 2 3 1\n1 2 3\n", ":2: expected 4 fields `B G R label`"},
      {"1 2 256 1\n", ":1: R = 256: expected 0..255"},
      {"1 -2 3 1\n", ":1: G = -2"},
      {"1 2 3 3\n", ":1: label = 3: expected 1 (skin) or 2 (non-skin)"},
      {"\n\r\n", "holds no pixel row"},
  };
  for (const Case& c : cases) {
    std::ofstream(p) << c.text;
    const std::string msg = message([&] { read_skin_pixel_table(p); });
    EXPECT_NE(msg.find(c.expected), std::string::npos) << "'" << c.text << "': " << msg;
    EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
  }
  std::ofstream(p) << "1,2,3,1\r\n4\t5\t6\t2\r\n";
  EXPECT_EQ(read_skin_pixel_table(p).bgr.size(), 2u);
}

}  // namespace
}  // namespace headloc
