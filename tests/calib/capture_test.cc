#include <gtest/gtest.h>

#include "headloc/calib/capture.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

std::vector<cv::Point2f> grid(cv::Point2f origin, float spacing = 20) {
  std::vector<cv::Point2f> c;
  for (int j = 0; j < 6; ++j)
    for (int i = 0; i < 9; ++i)
      c.emplace_back(origin.x + spacing * static_cast<float>(i),
                     origin.y + spacing * static_cast<float>(j));
  return c;
}

CaptureOptions options() {
  CaptureOptions o;
  o.still_px = 1.0;
  o.still_frames = 3;
  o.min_novelty_px = 25;
  o.target_views = 3;
  return o;
}

TEST(CaptureSession, CapturesAfterTheBoardIsHeldStill) {
  CaptureSession s({640, 480}, options());
  const auto l = grid({100, 100}), r = grid({80, 100});
  EXPECT_EQ(s.update(l, r), CaptureEvent::kMoving);  // first sighting: no motion estimate yet
  EXPECT_EQ(s.update(l, r), CaptureEvent::kSettling);
  EXPECT_EQ(s.update(l, r), CaptureEvent::kSettling);
  EXPECT_EQ(s.update(l, r), CaptureEvent::kCaptured);
  EXPECT_EQ(s.views().size(), 1u);
  // Holding the same pose longer captures nothing new.
  for (int i = 0; i < 4; ++i) EXPECT_NE(s.update(l, r), CaptureEvent::kCaptured);
  EXPECT_EQ(s.update(l, r), CaptureEvent::kTooSimilar);
}

TEST(CaptureSession, MotionAndLostBoardResetTheCount) {
  CaptureSession s({640, 480}, options());
  const auto r = grid({80, 100});
  EXPECT_EQ(s.update(grid({100, 100}), r), CaptureEvent::kMoving);
  EXPECT_EQ(s.update(grid({100, 100}), r), CaptureEvent::kSettling);
  EXPECT_EQ(s.update(grid({105, 100}), r), CaptureEvent::kMoving);  // 5 px > still_px
  EXPECT_EQ(s.update(std::nullopt, r), CaptureEvent::kNoBoard);
  EXPECT_EQ(s.still_count(), 0);
  EXPECT_TRUE(s.views().empty());
}

TEST(CaptureSession, ForcedCaptureNeedsBothBoards) {
  CaptureSession s({640, 480}, options());
  EXPECT_EQ(s.update(grid({100, 100}), std::nullopt, true), CaptureEvent::kNoBoard);
  EXPECT_EQ(s.update(grid({100, 100}), grid({90, 100}), true), CaptureEvent::kCaptured);
}

TEST(CaptureSession, EnoughViewsAndCoverage) {
  CaptureSession s({640, 480}, options());
  const cv::Point2f origins[] = {{0, 0}, {400, 0}, {0, 300}};
  for (const auto& o : origins) {
    const auto l = grid(o), r = grid(o);
    CaptureEvent e = CaptureEvent::kMoving;
    for (int i = 0; i < 10 && e != CaptureEvent::kCaptured; ++i) e = s.update(l, r);
    EXPECT_EQ(e, CaptureEvent::kCaptured);
  }
  EXPECT_TRUE(s.enough_views());
  // Three 160x100 px boards in a 8x6 grid of 80x80 cells: top-left corner cell is covered, the
  // bottom-right one is not.
  EXPECT_TRUE(s.left_coverage().covered(0, 0));
  EXPECT_FALSE(s.left_coverage().covered(7, 5));
  EXPECT_GT(s.left_coverage().covered_fraction(), 0.1);
  EXPECT_LT(s.left_coverage().covered_fraction(), 0.5);
}

TEST(CoverageGrid, CellsTileTheImage) {
  CoverageGrid g({640, 480}, 8, 6);
  EXPECT_EQ(g.cell_rect(7, 5), cv::Rect(560, 400, 80, 80));
  g.add({{639.9f, 479.9f}, {-5, 10}});  // outside points are ignored
  EXPECT_TRUE(g.covered(7, 5));
  EXPECT_DOUBLE_EQ(g.covered_fraction(), 1.0 / 48);
}

TEST(CaptureOptions, ValidateNamesTheField) {
  CaptureOptions o;
  o.target_views = 2;
  try {
    o.validate();
    FAIL();
  } catch (const OptionError& e) {
    EXPECT_STREQ(e.what(), "capture.target_views = 2: expected >= 3");
  }
}

}  // namespace
}  // namespace headloc
