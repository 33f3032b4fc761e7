// Ground-truth loading checked against the independent numbers in scenes.csv
// (check_mean_abs_diff = mean |I_left(x, y) - I_right(x - d, y)| over known pixels).
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/evaluation.h"

namespace headloc {
namespace {

const std::string kData = std::string(HEADLOC_SOURCE_DIR) + "/data/middlebury";

std::map<std::string, double> check_values() {
  std::ifstream in(kData + "/scenes.csv");
  std::string line;
  std::getline(in, line);
  std::map<std::string, double> out;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    out[cells[0]] = std::stod(cells[13]);
  }
  return out;
}

TEST(GroundTruth, MatchesThePublishedConsistencyCheck) {
  const auto expected = check_values();
  const auto scenes = read_scene_list(kData);
  ASSERT_EQ(scenes.size(), 6u);
  for (const StereoScene& s : scenes) {
    const cv::Mat l = load_image(s.left, ImageMode::kGray),
                  r = load_image(s.right, ImageMode::kGray);
    const cv::Mat gt = load_ground_truth(s.gt, s.gt_scale);
    ASSERT_EQ(gt.size(), l.size()) << s.name;
    double sum = 0;
    size_t n = 0;
    for (int y = 0; y < gt.rows; ++y)
      for (int x = 0; x < gt.cols; ++x) {
        const float d = gt.at<float>(y, x);
        if (!std::isfinite(d)) continue;
        const int xr = static_cast<int>(std::lround(x - d));
        if (xr < 0 || xr >= gt.cols) continue;
        sum += std::abs(l.at<uint8_t>(y, x) - r.at<uint8_t>(y, xr));
        ++n;
      }
    EXPECT_NEAR(sum / static_cast<double>(n), expected.at(s.name), 0.6) << s.name;
    EXPECT_GT(s.max_disparity, 0);
    EXPECT_EQ(s.max_disparity % 16, 0);
  }
}

TEST(Score, CountsInvalidAsBad) {
  cv::Mat gt(1, 4, CV_32FC1, cv::Scalar(10)), est(1, 4, CV_32FC1, cv::Scalar(10));
  gt.at<float>(0, 3) = kInvalidDisparity;  // unknown: not scored
  est.at<float>(0, 1) = kInvalidDisparity;
  est.at<float>(0, 2) = 11.5f;
  const DisparityScore s = score_disparity(est, gt);
  EXPECT_EQ(s.known, 3u);
  EXPECT_NEAR(s.bad1, 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.bad2, 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(s.coverage, 2.0 / 3.0, 1e-12);
}

TEST(SceneList, MalformedFilesAreClearErrors) {
  const auto dir = std::filesystem::temp_directory_path() / "headloc_scene_list_test";
  std::filesystem::create_directories(dir);
  const auto write = [&](const std::string& text) { std::ofstream(dir / "scenes.csv") << text; };
  const auto message = [&] {
    try {
      read_scene_list(dir);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  write("");
  EXPECT_NE(message().find("empty"), std::string::npos);
  write("scene,left\n");
  EXPECT_NE(message().find("lacks the column"), std::string::npos);
  write("scene,left,right,gt_left,gt_divisor,max_gt_disp_px\nx,a.png,b.png,g.png,four,10\n");
  EXPECT_NE(message().find("not a number"), std::string::npos);
  write("scene,left,right,gt_left,gt_divisor,max_gt_disp_px\nx,a.png,b.png,g.png,4,10\n");
  EXPECT_NE(message().find("missing file"), std::string::npos);
  write("scene,left,right,gt_left,gt_divisor,max_gt_disp_px\nx,a.png\n");
  EXPECT_NE(message().find("line 2"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(ConfidenceRanking, ScoresTheMostConfidentShareOfTheKnownPixels) {
  // Six known pixels (one unknown), five measured; the wrong ones are the least confident.
  const cv::Mat gt = (cv::Mat_<float>(1, 7) << 5, 5, 5, 5, 5, 5, kInvalidDisparity);
  const cv::Mat est = (cv::Mat_<float>(1, 7) << 5, 5.5f, 9, 5, 2, kInvalidDisparity, 5);
  const cv::Mat conf = (cv::Mat_<float>(1, 7) << 0.9f, 0.8f, 0.1f, 0.7f, 0.2f, 0, 1);
  const ConfidenceRanking r(est, conf, gt);
  EXPECT_DOUBLE_EQ(r.measured_share(), 5.0 / 6.0);
  EXPECT_DOUBLE_EQ(r.at_coverage(0.5).bad1, 0.0);  // the three most confident: all right
  EXPECT_FLOAT_EQ(r.at_coverage(0.5).threshold, 0.7f);
  EXPECT_DOUBLE_EQ(r.at_coverage(4.0 / 6.0).bad1, 0.25);
  EXPECT_TRUE(std::isnan(r.at_coverage(1.0).bad1));  // more than was measured
  const SparsificationPoint t = r.at_threshold(0.15f);
  EXPECT_DOUBLE_EQ(t.coverage, 4.0 / 6.0);
  EXPECT_DOUBLE_EQ(t.bad1, 0.25);
  EXPECT_DOUBLE_EQ(r.at_threshold(0.95f).coverage, 0.0);
}

TEST(ScoreDisparity, WithAMaskCountsMaskedPixelsAsMissing) {
  const cv::Mat gt = (cv::Mat_<float>(1, 4) << 5, 5, 5, 5);
  const cv::Mat est = (cv::Mat_<float>(1, 4) << 5, 9, 5, 5);
  const cv::Mat mask = (cv::Mat_<uint8_t>(1, 4) << 255, 0, 255, 0);
  const DisparityScore s = score_disparity(est, mask, gt);
  EXPECT_DOUBLE_EQ(s.coverage, 0.5);
  EXPECT_DOUBLE_EQ(s.bad1_measured, 0.0);
}

}  // namespace
}  // namespace headloc
