// The coverage map's rules on a rig and a background whose answers are known by hand
// (coverage.h): the image and range rule, the left and right occlusion checks, unknown
// background; the zones' shares, where the blind part is and the start-up check's words; the JSON,
// the picture and the config keys.
#include <gtest/gtest.h>

#include <limits>

#include "headloc/core/error.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/coverage.h"

namespace headloc {
namespace {

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "text: " << (text)

constexpr double kFocal = 500, kBaseline = 0.1;  // f B = 50 px m
constexpr double kWallDisparity = 10;            // the wall at Z = 5 m
constexpr double kPatchDisparity = 25;           // the patch at Z = 2 m
// The patch: sampling columns [80, 90) and rows [50, 70), stride 4: pixels x 320..356, y 200..276.
constexpr int kPatchCol0 = 80, kPatchCol1 = 90, kPatchRow0 = 50, kPatchRow1 = 70;

Rig rig() { return make_rectified_rig({640, 480}, kFocal, {319.5, 239.5}, kBaseline); }

// A wall at 5 m with a patch at 2 m in front of it, and one unknown sampling point (10, 10).
BackgroundModel background() {
  BackgroundModel b;
  b.image_size = {640, 480};
  b.stride = 4;
  b.frames = 1;
  b.disparity = cv::Mat(120, 160, CV_32F, cv::Scalar(kWallDisparity));
  b.disparity(cv::Range(kPatchRow0, kPatchRow1), cv::Range(kPatchCol0, kPatchCol1))
      .setTo(kPatchDisparity);
  b.disparity.at<float>(10, 10) = std::numeric_limits<float>::infinity();
  return b;
}

// The point of the left rectified frame at pixel (u, v), depth z.
cv::Vec3d at_pixel(double u, double v, double z) {
  return {(u - 319.5) * z / kFocal, (v - 239.5) * z / kFocal, z};
}

TEST(CoverageView, ImageRangeAndOcclusionRules) {
  const BackgroundModel bg = background();
  CoverageOptions o;  // max_disparity 64, block 9: 4 px at each edge
  const CoverageView view(rig(), &bg, o);
  EXPECT_TRUE(view.occlusion_checked());
  // Behind the patch in the left view.
  EXPECT_EQ(view.classify(at_pixel(338, 240, 4)), CellView::kHiddenLeft);
  // In front of the patch: seen.
  EXPECT_EQ(view.classify(at_pixel(338, 240, 1.5)), CellView::kSeen);
  // Just left of the patch at 4 m (d 12.5, right column 297.5): the patch's left edge lands at
  // 320 - 25 = 295 in the right image, left of 297.5: it covers the point there.
  EXPECT_EQ(view.classify(at_pixel(310, 240, 4)), CellView::kHiddenRight);
  // Farther left (right column 267.5, left of the patch's 295): seen by both.
  EXPECT_EQ(view.classify(at_pixel(280, 240, 4)), CellView::kSeen);
  // Right of the patch: the patch moves away from it in the right image.
  EXPECT_EQ(view.classify(at_pixel(380, 240, 4)), CellView::kSeen);
  // The unknown sampling point (pixel 40, 40).
  EXPECT_EQ(view.classify(at_pixel(40, 40, 4)), CellView::kUnknown);
  // Range: d = 50 / 0.7 = 71 > 63.
  EXPECT_EQ(view.classify(at_pixel(400, 240, 0.7)), CellView::kTooNear);
  EXPECT_EQ(view.classify(at_pixel(400, 240, 50.0 / 63.0 + 0.01)), CellView::kSeen);
  // Out of view: beyond the right edge, above the top, behind, and a right column < 4 (u 20 at
  // d 25 is right column -5).
  EXPECT_EQ(view.classify(at_pixel(700, 240, 4)), CellView::kOutOfView);
  EXPECT_EQ(view.classify(at_pixel(300, 2, 4)), CellView::kOutOfView);
  EXPECT_EQ(view.classify(cv::Vec3d(0, 0, -1)), CellView::kOutOfView);
  EXPECT_EQ(view.classify(at_pixel(20, 240, 2)), CellView::kOutOfView);
  EXPECT_EQ(view.classify(at_pixel(30, 240, 2)), CellView::kSeen);  // right column 5
  // The window's half side is the edge: row 3 is out, row 4 in (block 9); a wider block moves it.
  EXPECT_EQ(image_view_of(rig(), o, at_pixel(300, 3, 4)), CellView::kOutOfView);
  EXPECT_EQ(image_view_of(rig(), o, at_pixel(300, 4, 4)), CellView::kSeen);
  o.block = 15;
  EXPECT_EQ(image_view_of(rig(), o, at_pixel(300, 4, 4)), CellView::kOutOfView);
  // Without a background only the view and range count.
  const CoverageView bare(rig(), nullptr, CoverageOptions{});
  EXPECT_FALSE(bare.occlusion_checked());
  EXPECT_EQ(bare.classify(at_pixel(338, 240, 4)), CellView::kSeen);
  EXPECT_EQ(bare.classify(at_pixel(310, 240, 4)), CellView::kSeen);
}

TEST(CoverageView, ABackgroundOfAnotherSizeAndBadOptionsAreRefused) {
  BackgroundModel bg = background();
  bg.image_size = {320, 240};
  EXPECT_THROW(CoverageView(rig(), &bg, CoverageOptions{}), Error);
  CoverageOptions o;
  o.block = 8;
  EXPECT_THROW(o.validate(), OptionError);
  o = {};
  o.heights_m.clear();
  EXPECT_THROW(o.validate(), OptionError);
  o = {};
  o.occlusion_tolerance_m = 0;
  EXPECT_THROW(o.validate(), OptionError);
}

// The floor 2 m below a level camera, the hazard 5 m ahead on it: the floor frame's y is the
// camera's z, the camera's foot at y = -5.
const cv::Vec4d kFloor(0, -1, 0, 2);
const cv::Vec3d kHazard(0, 2, 5);

std::vector<Zone> zones() {
  return {{"approach", ZoneKind::kWarning, 2.0}, {"danger", ZoneKind::kStop, 1.0}};
}

// A hand-made map over [-2, 2] x [-2, 2]: unseen where blind(x, y).
template <typename Blind>
CoverageMap map_where(Blind blind, CellView why = CellView::kOutOfView) {
  CoverageMap m;
  m.cell_m = 0.1;
  m.x0_m = m.y0_m = -2;
  m.cols = m.rows = 40;
  m.heights_m = {0.3, 1.0, 1.8};
  m.floor = kFloor;
  m.hazard_left = kHazard;
  m.camera_foot_xy = FloorFrame(kFloor, kHazard).to_floor({0, 0, 0});
  for (int h = 0; h < 3; ++h) {
    cv::Mat v(m.rows, m.cols, CV_8UC1, cv::Scalar(0));
    for (int r = 0; r < m.rows; ++r)
      for (int c = 0; c < m.cols; ++c) {
        const cv::Vec2d xy = m.cell_center(r, c);
        if (h == 1 && blind(xy[0], xy[1])) v.at<std::uint8_t>(r, c) = static_cast<uint8_t>(why);
      }
    m.views.push_back(v);
  }
  return m;
}

TEST(ZoneCoverage, SharesAndWhereTheBlindPartIs) {
  // Unseen: the floor nearer the camera than 0.5 m before the hazard.
  const CoverageMap m = map_where([](double, double y) { return y < -0.5; });
  EXPECT_NEAR(m.camera_foot_xy[1], -5, 1e-9);
  const std::vector<ZoneCoverage> zc = zone_coverage(m, zones());
  ASSERT_EQ(zc.size(), 2u);
  const ZoneCoverage& stop = zc[1];
  EXPECT_EQ(stop.name, "danger");
  // The disc of 1 m holds ~314 cell centres; the segment beyond 0.5 m of it ~20%.
  EXPECT_NEAR(stop.cells, 314, 12);
  EXPECT_EQ(stop.unseen[0], 0);
  EXPECT_EQ(stop.unseen[2], 0);
  EXPECT_NEAR(stop.uncovered_share(1), 0.196, 0.03);
  EXPECT_EQ(stop.out_of_view[1], stop.unseen[1]);
  const BlindPart b = blind_part(m, zones()[1], 1);
  EXPECT_EQ(b.cells, stop.unseen[1]);
  EXPECT_EQ(b.direction, "towards the camera");
  EXPECT_NEAR(b.min_distance_m, 0.55, 0.01);
  EXPECT_NEAR(b.max_distance_m, 1.0, 0.05);
  const std::string text = describe_blind_part(stop, b, 1.0);
  EXPECT_CONTAINS(text, "stop zone 'danger': 2");
  EXPECT_CONTAINS(text,
                  "% of its floor not seen at 1.0 m (out of the cameras' view), within 0.6-1.0 "
                  "m of the hazard, towards the camera");
  // The other bearings.
  EXPECT_EQ(
      blind_part(map_where([](double, double y) { return y > 0.5; }), zones()[1], 1).direction,
      "away from the camera");
  EXPECT_EQ(
      blind_part(map_where([](double x, double) { return x > 0.5; }), zones()[1], 1).direction,
      "to the camera's right");
  EXPECT_EQ(
      blind_part(map_where([](double x, double) { return x < -0.5; }), zones()[1], 1).direction,
      "to the camera's left");
  EXPECT_EQ(blind_part(map_where([](double x, double y) { return std::hypot(x, y) > 0.8; }),
                       zones()[1], 1)
                .direction,
            "all around the hazard");
  // Hidden rather than out of view.
  const CoverageMap hidden =
      map_where([](double, double y) { return y < -0.5; }, CellView::kHiddenRight);
  EXPECT_CONTAINS(describe_blind_part(zone_coverage(hidden, zones())[1],
                                      blind_part(hidden, zones()[1], 1), 1.0),
                  "(hidden behind static objects)");
}

TEST(CoverageCheck, RefusesABlindStopZoneAndNamesWhereItIs) {
  const CoverageMap m = map_where([](double, double y) { return y < -0.5; });
  CoverageCheckOptions o;  // 5%
  const CoverageCheck refused = check_coverage(m, zones(), o);
  EXPECT_FALSE(refused.passed());
  ASSERT_EQ(refused.blind.size(), 1u);  // the warning zone is not checked
  EXPECT_CONTAINS(refused.blind[0], "stop zone 'danger'");
  EXPECT_CONTAINS(refused.blind[0], "towards the camera");
  o.max_uncovered_stop_share = 0.25;
  EXPECT_TRUE(check_coverage(m, zones(), o).passed());
  // The whole map seen: passes at 0%.
  o.max_uncovered_stop_share = 0;
  EXPECT_TRUE(check_coverage(map_where([](double, double) { return false; }), zones(), o).passed());
  o.check_height_m = 1.2;  // not a height of the map
  EXPECT_THROW(check_coverage(m, zones(), o), Error);
  o = {};
  o.max_uncovered_stop_share = 1.5;
  EXPECT_THROW(o.validate(), OptionError);
  // The report: one line per zone with its shares at every height.
  const std::string report = coverage_report(m, zones());
  EXPECT_CONTAINS(report, "40 x 40 floor cells of 0.10 m");
  EXPECT_CONTAINS(report, "stop zone 'danger' (");
  EXPECT_CONTAINS(report, "0.0% at 0.3 m, ");
  EXPECT_CONTAINS(report, "NOT checked");  // occlusion_checked is false
}

TEST(CoverageMap, TheGridCoversTheZonesAndItsPointsStandOnTheFloor) {
  std::vector<Zone> z = zones();
  z.push_back({"slow", ZoneKind::kSlow, 0, FloorBox{-1.5, 1.5, -1.5, 3.0}});
  z[0].distance_m = 3.5;  // the warning zone surrounds the box
  validate_zones(z);
  const CoverageMap m = compute_coverage(rig(), kFloor, kHazard, z, nullptr);
  EXPECT_NEAR(m.x0_m, -4.0, 1e-9);  // -3.5 - 0.5
  EXPECT_NEAR(m.y0_m, -4.0, 1e-9);
  EXPECT_EQ(m.cols, 80);
  EXPECT_EQ(m.rows, 80);
  ASSERT_EQ(m.views.size(), 3u);
  const int h = m.height_index(1.0);
  ASSERT_EQ(h, 1);
  const cv::Vec3d p = m.point_left(h, 40, 40);  // the cell whose corner is the hazard
  EXPECT_NEAR(height_above_floor(p, kFloor), 1.0, 1e-9);
  EXPECT_NEAR(p[2], 5.05, 1e-9);
  // A level camera 2 m up whose lowest matched row (475) is 25 degrees down sees 1.0 m heights
  // from Z = 2.1 m: the cells nearer the camera are out of view, those ahead seen.
  EXPECT_EQ(m.view(h, 0, 40), CellView::kOutOfView);  // y = -3.95: Z 1.05
  EXPECT_EQ(m.view(h, 40, 40), CellView::kSeen);
  EXPECT_EQ(m.height_index(0.5), -1);
  // JSON for a page: the same grid, one string per row.
  const nlohmann::ordered_json j = coverage_json(m, z);
  EXPECT_EQ(j["cols"], 80);
  EXPECT_EQ(j["views"].size(), 3u);
  EXPECT_EQ(j["views"][1].size(), 80u);
  EXPECT_EQ(j["views"][1][0].get<std::string>().size(), 80u);
  EXPECT_EQ(j["views"][1][0].get<std::string>()[40], 'o');
  EXPECT_EQ(j["views"][1][40].get<std::string>()[40], 's');
  EXPECT_EQ(j["zones"].size(), 3u);
  EXPECT_FALSE(j["occlusion_checked"].get<bool>());
}

TEST(CoveragePicture, OnePanelPerHeightWithTheCellColours) {
  const CoverageMap m = map_where([](double, double y) { return y < -0.5; });
  const cv::Mat img = draw_coverage_map(m, zones(), 4);
  ASSERT_EQ(img.type(), CV_8UC3);
  EXPECT_EQ(img.rows, 20 + 40 * 4 + 10 + 48);
  EXPECT_GE(img.cols, 3 * 40 * 4);
  // The middle panel (1.0 m): its bottom left cell is out of view (grey), its top left seen.
  const int left = 10 + 40 * 4 + 10;
  EXPECT_EQ(img.at<cv::Vec3b>(20 + 40 * 4 - 2, left + 2), cv::Vec3b(90, 90, 90));
  EXPECT_EQ(img.at<cv::Vec3b>(20 + 30, left + 2), cv::Vec3b(150, 220, 150));
  EXPECT_THROW(draw_coverage_map(m, zones(), 0), OptionError);
}

TEST(CoverageConfig, KeysParseAndMalformedValuesAreNamed) {
  const std::string base =
      "rig: r.yml\nhazard: [0, 0, 2]\nzones: [{name: danger, kind: stop, distance_m: 1}]\n";
  const MonitorConfig defaults = parse_monitor_config(base, "/tmp/c.yml");
  EXPECT_DOUBLE_EQ(defaults.coverage.max_uncovered_stop_share, 0.05);
  EXPECT_FALSE(defaults.coverage.warn_only);
  const MonitorConfig c = parse_monitor_config(
      base + "coverage: {max_uncovered_stop_share: 0.2, warn_only: true}\n", "/tmp/c.yml");
  EXPECT_DOUBLE_EQ(c.coverage.max_uncovered_stop_share, 0.2);
  EXPECT_TRUE(c.coverage.warn_only);
  const auto error = [&](const std::string& extra) {
    try {
      parse_monitor_config(base + extra, "/tmp/c.yml");
    } catch (const FileError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_CONTAINS(error("coverage: {max_uncovered_stop_share: 1.5}\n"),
                  "coverage.max_uncovered_stop_share");
  EXPECT_CONTAINS(error("coverage: {max_uncovered_stop_share: -0.1}\n"), "[0, 1]");
  EXPECT_CONTAINS(error("coverage: {max_uncovered_stop_share: lots}\n"),
                  "coverage.max_uncovered_stop_share = lots");
  EXPECT_CONTAINS(error("coverage: {warn_only: maybe}\n"), "coverage.warn_only = maybe");
  EXPECT_CONTAINS(error("coverage: {max_share: 0.1}\n"), "unknown key 'coverage.max_share'");
  EXPECT_CONTAINS(error("coverage: 0.1\n"), "coverage");
}

}  // namespace
}  // namespace headloc
