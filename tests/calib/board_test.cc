#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "headloc/calib/board.h"
#include "headloc/calib/image_pairs.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(BoardSpec, ParsesColsByRows) {
  const BoardSpec b = parse_board("9x6", 0.025);
  EXPECT_EQ(b.cols, 9);
  EXPECT_EQ(b.rows, 6);
  EXPECT_DOUBLE_EQ(b.square_m, 0.025);
  EXPECT_EQ(parse_board(" 7X5 ", 0.03).corner_count(), 35);
}

TEST(BoardSpec, RejectsMalformedBoardsWithTheValue) {
  EXPECT_NE(error_of([] { parse_board("9-6", 0.025); }).find("board = 9-6: expected COLSxROWS"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_board("x6", 0.025); }).find("board = x6"), std::string::npos);
  EXPECT_NE(error_of([] { parse_board("1x6", 0.025); }).find("board.cols = 1"), std::string::npos);
  EXPECT_NE(error_of([] { parse_board("9x6", 0.0); }).find("board.square_m = 0"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_board("99999999999999x6", 0.02); }).find("too large"),
            std::string::npos);
}

TEST(BoardSpec, ObjectPointsRowByRow) {
  const BoardSpec b = parse_board("3x2", 0.5);
  const auto p = board_object_points(b);
  ASSERT_EQ(p.size(), 6u);
  EXPECT_EQ(p[1], cv::Point3f(0.5f, 0, 0));
  EXPECT_EQ(p[3], cv::Point3f(0, 0.5f, 0));
}

TEST(BoardFile, ShippedBoardsRead) {
  const BoardSpec b =
      read_board(std::string(HEADLOC_SOURCE_DIR) + "/calib/boards/sourishg-9x6-24.23mm.yml");
  EXPECT_EQ(b.cols, 9);
  EXPECT_EQ(b.rows, 6);
  EXPECT_DOUBLE_EQ(b.square_m, 0.02423);
}

TEST(BoardFile, MalformedFilesNameTheFileAndKey) {
  const auto dir = std::filesystem::path(HEADLOC_BINARY_DIR) / "calib_board_files";
  std::filesystem::create_directories(dir);
  const std::pair<const char*, const char*> cases[] = {
      {"%YAML:1.0\n---\ncols: 9\nsquare_m: 0.02\n", "missing key 'rows'"},
      {"%YAML:1.0\n---\ncols: 9.5\nrows: 6\nsquare_m: 0.02\n", "whole corner counts"},
      {"%YAML:1.0\n---\ncols: nine\nrows: 6\nsquare_m: 0.02\n", "key 'cols' must be a number"},
      {"%YAML:1.0\n---\ntype: circles\ncols: 9\nrows: 6\nsquare_m: 0.02\n",
       "key 'type' must be 'chessboard'"},
      {"%YAML:1.0\n---\ncols: 9\nrows: 6\nsquare_m: -0.02\n", "board.square_m = -0.02"},
      {"this is { not yaml", ""},
  };
  int i = 0;
  for (const auto& [text, expected] : cases) {
    const auto path = dir / ("board" + std::to_string(i++) + ".yml");
    std::ofstream(path) << text;
    const std::string msg = error_of([&] { read_board(path); });
    EXPECT_EQ(msg.rfind(path.string() + ": ", 0), 0u) << msg;
    EXPECT_NE(msg.find(expected), std::string::npos) << msg;
  }
  EXPECT_NE(error_of([&] { read_board(dir / "missing.yml"); }).find("no such board file"),
            std::string::npos);
}

TEST(Detection, AdaptiveWindowFollowsSpacingAndClamps) {
  DetectionOptions o;
  o.window_fraction = 0.3;
  o.min_half_window_px = 2;
  o.max_half_window_px = 8;
  EXPECT_EQ(adaptive_half_window(20.0, o), 6);
  EXPECT_EQ(adaptive_half_window(4.0, o), 2);
  EXPECT_EQ(adaptive_half_window(100.0, o), 8);
  o.window_fraction = 0.7;
  EXPECT_NE(error_of([&] { o.validate(); }).find("detection.window_fraction = 0.7"),
            std::string::npos);
}

TEST(Detection, MinCornerSpacing) {
  // 3x2 grid, spacing 10 along rows and 7 down columns.
  std::vector<cv::Point2f> c;
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 3; ++i)
      c.emplace_back(10.0f * static_cast<float>(i), 7.0f * static_cast<float>(j));
  EXPECT_NEAR(min_corner_spacing(c, {3, 2}), 7.0, 1e-9);
}

TEST(Detection, BlankImageIsNoBoardNotAnError) {
  const cv::Mat blank(120, 160, CV_8UC1, cv::Scalar(128));
  EXPECT_FALSE(detect_board(blank, parse_board("9x6", 0.025)).has_value());
}

TEST(ImagePairs, FileNumberIsTheLastRunOfDigits) {
  EXPECT_EQ(file_number("a/left07.jpg"), 7);
  EXPECT_EQ(file_number("cam2_img13.png"), 13);
  EXPECT_EQ(file_number("right1.jpg"), 1);
  EXPECT_EQ(file_number("left.jpg"), -1);
}

TEST(ImagePairs, MatchesByNumberNotByOrder) {
  const auto pairs =
      match_pairs({"l/left2.jpg", "l/left10.jpg"}, {"r/right10.jpg", "r/right02.jpg"});
  ASSERT_EQ(pairs.size(), 2u);
  EXPECT_EQ(pairs[0].index, 2);
  EXPECT_EQ(pairs[0].right, "r/right02.jpg");
  EXPECT_EQ(pairs[1].right, "r/right10.jpg");
}

TEST(ImagePairs, ErrorsNameTheFiles) {
  EXPECT_NE(error_of([] {
              match_pairs({"left1.jpg", "left2.jpg"}, {"right1.jpg"});
            }).find("the left glob matches 2 files and the right glob 1"),
            std::string::npos);
  EXPECT_NE(error_of([] {
              match_pairs({"left1.jpg"}, {"right2.jpg"});
            }).find("left image left1.jpg (number 1) has no right image"),
            std::string::npos);
  EXPECT_NE(error_of([] { match_pairs({"left.jpg"}, {"right1.jpg"}); }).find("has no number"),
            std::string::npos);
  EXPECT_NE(error_of([] {
              match_pairs({"a1.jpg", "b01.jpg"}, {"r1.jpg", "r2.jpg"});
            }).find("carry the same number 1"),
            std::string::npos);
}

TEST(ImagePairs, GlobWithoutMatchNamesThePattern) {
  EXPECT_EQ(error_of([] { expand_glob("/nonexistent-folder/left*.png", "--left"); }),
            "--left '/nonexistent-folder/left*.png' matches no file");
}

TEST(ImagePairs, GlobFindsSortedFiles) {
  const auto files = expand_glob(
      std::string(HEADLOC_SOURCE_DIR) + "/data/calib/opencv-samples/left0*.jpg", "--left");
  ASSERT_EQ(files.size(), 9u);
  EXPECT_EQ(files.front().filename(), "left01.jpg");
  EXPECT_TRUE(std::is_sorted(files.begin(), files.end()));
}

}  // namespace
}  // namespace headloc
