// Commissioning a rendered cell (issue 15): the floor from a chessboard lying on it and the hazard
// from an ArUco marker at the robot base, against the renderer's truth. Acceptance: floor normal
// within 1 degree and height within 2 cm, hazard within 3 cm.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "../common/commissioning_cell.h"
#include "headloc/calib/floor_board.h"
#include "headloc/calib/marker.h"
#include "headloc/core/error.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
using namespace testing_commission;

constexpr double kMaxNormalDeg = 1.0;  // the acceptance
constexpr double kMaxHeightM = 0.02;
constexpr double kMaxHazardM = 0.03;

const SyntheticScene& cell(int which) {
  static const SyntheticScene a = render_scene(cell_options(), textures());
  static const SyntheticScene b = [] {
    CellOptions c;
    c.board_xy = {0.4, 2.7};
    c.board_yaw_rad = -0.4;
    c.marker_xy = {-1.2, 4.2};
    c.seed = 2;
    return render_scene(cell_options(c), textures());
  }();
  static const SyntheticScene none = [] {
    CellOptions c;
    c.board = c.marker = false;
    return render_scene(cell_options(c), textures());
  }();
  return which == 0 ? a : which == 1 ? b : none;
}

BoardFloorOptions thick_board() {
  BoardFloorOptions o;
  o.board_thickness_m = kBoardThicknessM;
  return o;
}

class FloorFromBoardCells : public ::testing::TestWithParam<int> {};

TEST_P(FloorFromBoardCells, NormalWithinOneDegreeHeightWithinTwoCm) {
  const SyntheticScene& s = cell(GetParam());
  const BoardFloor r =
      measure_floor_from_board(s.rig, s.left, s.right, floor_board(), thick_board());
  ASSERT_TRUE(r.ok) << r.refused;
  const cv::Vec4d truth = *s.rig.floor_plane;
  const double angle = plane_angle_deg(r.floor_plane, truth);
  const double height = r.camera_height_m - truth[3];
  std::cout << "cell " << GetParam() << ": board at " << r.board_distance_m << " m, normal error "
            << angle << " deg, height error " << height * 1000 << " mm, plane rms "
            << r.board_fit.rms_m * 1000 << " mm, row error " << r.row_error_rms_px << " px, square "
            << r.square_measured_m * 1000 << " mm\n";
  EXPECT_LT(angle, kMaxNormalDeg);
  EXPECT_LT(std::abs(height), kMaxHeightM);
  EXPECT_NEAR(r.tilt_deg, 25.0, kMaxNormalDeg);
  // Without the thickness the floor would be the board's top: 5 mm higher.
  BoardFloorOptions thin = thick_board();
  thin.board_thickness_m = 0;
  const BoardFloor top = measure_floor_from_board(s.rig, s.left, s.right, floor_board(), thin);
  ASSERT_TRUE(top.ok);
  EXPECT_NEAR(r.camera_height_m - top.camera_height_m, kBoardThicknessM, 1e-9);
}

INSTANTIATE_TEST_SUITE_P(RenderedCell, FloorFromBoardCells, ::testing::Values(0, 1));

TEST(FloorFromBoard, RefusesWithoutTheBoard) {
  const SyntheticScene& s = cell(2);
  const BoardFloor r = measure_floor_from_board(s.rig, s.left, s.right, floor_board());
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.refused.find("not found in the left and right views"), std::string::npos)
      << r.refused;
}

TEST(FloorFromBoard, RefusesAWrongSquareSize) {
  const SyntheticScene& s = cell(0);
  const BoardFloor r = measure_floor_from_board(s.rig, s.left, s.right, BoardSpec{9, 6, 0.12});
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.refused.find("squares measure"), std::string::npos) << r.refused;
}

TEST(FloorFromBoard, RefusesARigThatDoesNotMatchTheCameras) {
  const SyntheticScene& s = cell(0);
  Rig shifted = s.rig;  // the right camera's principal point 3 px off: a stale calibration
  shifted.K2(1, 2) += 3;
  const BoardFloor r = measure_floor_from_board(shifted, s.left, s.right, floor_board());
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.refused.find("px RMS apart in height"), std::string::npos) << r.refused;
}

// A fresh temporary folder holding rig.yml: the rig as a calibration writes it, without a floor.
fs::path folder_with_rig_without_floor(const std::string& name, const Rig& rig) {
  fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  Rig no_floor = rig;
  no_floor.floor_plane.reset();
  no_floor.camera_height.reset();
  write_rig(no_floor, dir / "rig.yml");
  return dir;
}

TEST(FloorFromBoard, RunWritesTheRigWithBackupReportAndPicture) {
  const SyntheticScene& s = cell(0);
  const fs::path dir = folder_with_rig_without_floor("headloc_floor_board_run", s.rig);
  save_image(dir / "left.png", s.left);
  save_image(dir / "right.png", s.right);
  FloorFromBoardRun run;
  run.rig = dir / "rig.yml";
  run.left = dir / "left.png";
  run.right = dir / "right.png";
  run.report = dir / "floor.json";
  run.picture = dir / "floor.png";
  run.board = floor_board();
  run.options = thick_board();
  const BoardFloor r = run_floor_from_board(run);
  ASSERT_TRUE(r.ok);
  const Rig back = read_rig(dir / "rig.yml");
  ASSERT_TRUE(back.floor_plane && back.camera_height);
  for (int k = 0; k < 4; ++k) EXPECT_NEAR((*back.floor_plane)[k], r.floor_plane[k], 1e-9);
  EXPECT_NEAR(*back.camera_height, r.camera_height_m, 1e-9);
  EXPECT_LT(plane_angle_deg(*back.floor_plane, *s.rig.floor_plane), kMaxNormalDeg);
  const Rig backup = read_rig(dir / "rig.yml.bak");
  EXPECT_FALSE(backup.floor_plane.has_value());
  std::ifstream report(dir / "floor.json");
  const nlohmann::json j = nlohmann::json::parse(report);
  EXPECT_TRUE(j.at("ok").get<bool>());
  EXPECT_NEAR(j.at("camera_height_m").get<double>(), r.camera_height_m, 1e-9);
  EXPECT_EQ(j.at("corners").get<int>(), 54);
  const cv::Mat picture = load_image(dir / "floor.png", ImageMode::kColor);
  EXPECT_EQ(picture.size(), s.left.size());
  EXPECT_GT(cv::norm(picture, s.left, cv::NORM_L1), 0);  // the grid and corners are drawn
  // Refused: the report says why, the rig is left alone.
  save_image(dir / "empty_left.png", cell(2).left);
  save_image(dir / "empty_right.png", cell(2).right);
  const std::string before = [&] {
    std::ifstream in(dir / "rig.yml");
    return std::string(std::istreambuf_iterator<char>(in), {});
  }();
  run.left = dir / "empty_left.png";
  run.right = dir / "empty_right.png";
  EXPECT_THROW(run_floor_from_board(run), Error);
  std::ifstream in(dir / "rig.yml");
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(in), {}), before);
  std::ifstream refused(dir / "floor.json");
  EXPECT_FALSE(nlohmann::json::parse(refused).at("ok").get<bool>());
  fs::remove_all(dir);
}

// A fake pair of live cameras: serves the given pairs in turn (the last one again and again);
// after `stop_after` pairs it fails like an unplugged camera.
PairGrabber serve(std::vector<const SyntheticScene*> pairs, int stop_after = 1000) {
  auto i = std::make_shared<int>(0);
  return [pairs = std::move(pairs), i, stop_after](cv::Mat& left, cv::Mat& right) {
    if (*i >= stop_after) return false;
    const std::size_t k = std::min(static_cast<std::size_t>((*i)++), pairs.size() - 1);
    const SyntheticScene& s = *pairs[k];
    left = s.left.clone();
    right = s.right.clone();
    return true;
  };
}

LiveFloorOptions quick_live() {
  LiveFloorOptions o;
  o.skip_frames = 2;
  o.max_frames = 8;
  o.agreeing = 3;
  return o;
}

TEST(FloorFromBoardLive, TakesTheFirstAgreeingPairsAfterTheBoardAppears) {
  const SyntheticScene &board = cell(0), &empty = cell(2);
  // Two skipped pairs, two without the board, then the board.
  const LiveBoardFloor r =
      measure_floor_live(board.rig, serve({&empty, &empty, &empty, &empty, &board}), floor_board(),
                         thick_board(), quick_live());
  ASSERT_TRUE(r.floor.ok) << r.floor.refused;
  EXPECT_EQ(r.frames, 2 + 3) << "two pairs without the board, then three agreeing ones";
  const BoardFloor one =
      measure_floor_from_board(board.rig, board.left, board.right, floor_board(), thick_board());
  for (int k = 0; k < 4; ++k) EXPECT_DOUBLE_EQ(r.floor.floor_plane[k], one.floor_plane[k]);
  EXPECT_EQ(cv::norm(r.left_raw, board.left, cv::NORM_INF), 0);
  EXPECT_LT(plane_angle_deg(r.floor.floor_plane, *board.rig.floor_plane), kMaxNormalDeg);
}

TEST(FloorFromBoardLive, RefusesWithoutABoardOrWhenTheMeasurementsDisagree) {
  const SyntheticScene &a = cell(0), &b = cell(1), &empty = cell(2);
  LiveFloorOptions few = quick_live();
  few.max_frames = 4;
  const LiveBoardFloor none =
      measure_floor_live(a.rig, serve({&empty}), floor_board(), thick_board(), few);
  EXPECT_FALSE(none.floor.ok);
  EXPECT_EQ(none.frames, 4);
  EXPECT_NE(none.floor.refused.find("no 3 consecutive pairs measured the same floor in 4"),
            std::string::npos)
      << none.floor.refused;
  EXPECT_NE(none.floor.refused.find("not found in the left and right views"), std::string::npos)
      << none.floor.refused;
  // The two cells' boards measure floors 4 mm apart: with a 1 mm tolerance every pair starts a new
  // run, as a board being moved would.
  LiveFloorOptions strict = quick_live();
  strict.agree_m = 0.001;
  strict.max_frames = 4;
  const LiveBoardFloor moving = measure_floor_live(a.rig, serve({&a, &a, &a, &b, &a, &b}),
                                                   floor_board(), thick_board(), strict);
  EXPECT_FALSE(moving.floor.ok);
  EXPECT_NE(moving.floor.refused.find("moved from the one before"), std::string::npos)
      << moving.floor.refused;
  // Cameras that stop delivering are an error, not a refusal.
  EXPECT_THROW(
      measure_floor_live(a.rig, serve({&a}, 3), floor_board(), thick_board(), quick_live()), Error);
  LiveFloorOptions bad = quick_live();
  bad.agreeing = 0;
  EXPECT_THROW(bad.validate(), OptionError);
  bad = quick_live();
  bad.agree_deg = 0;
  EXPECT_THROW(bad.validate(), OptionError);
}

TEST(FloorFromBoardLive, RunWritesTheRigAndSavesThePairUsed) {
  const SyntheticScene& s = cell(0);
  const fs::path dir = folder_with_rig_without_floor("headloc_floor_board_live", s.rig);
  FloorFromBoardRun run;
  run.rig = dir / "rig.yml";
  run.board = floor_board();
  run.options = thick_board();
  run.grab = serve({&s});
  run.live = quick_live();
  run.save_dir = dir;
  std::vector<std::string> lines;
  run.progress = [&](const std::string& l) { lines.push_back(l); };
  const BoardFloor r = run_floor_from_board(run);
  ASSERT_TRUE(r.ok);
  const Rig back = read_rig(dir / "rig.yml");
  ASSERT_TRUE(back.floor_plane.has_value());
  EXPECT_LT(plane_angle_deg(*back.floor_plane, *s.rig.floor_plane), kMaxNormalDeg);
  EXPECT_FALSE(read_rig(dir / "rig.yml.bak").floor_plane.has_value());
  const cv::Mat saved = load_image(dir / "floor_left.png", ImageMode::kColor);
  EXPECT_EQ(cv::norm(saved, s.left, cv::NORM_INF), 0);
  EXPECT_TRUE(fs::exists(dir / "floor_right.png"));
  ASSERT_FALSE(lines.empty());
  EXPECT_NE(lines.back().find("3 of 3 agreeing"), std::string::npos) << lines.back();
  fs::remove_all(dir);
}

class MarkerCells : public ::testing::TestWithParam<int> {};

TEST_P(MarkerCells, HazardWithinThreeCm) {
  const SyntheticScene& s = cell(GetParam());
  MarkerOptions o;
  o.side_m = kMarkerSideM;
  const MarkerLocation m = locate_marker(s.rig, s.left, s.right, kMarkerId, o);
  ASSERT_TRUE(m.ok) << m.refused;
  const cv::Vec3d truth = s.posters.at(1).center_left;
  const double error = cv::norm(m.center_left - truth);
  std::cout << "cell " << GetParam() << ": marker at " << cv::norm(truth) << " m, error "
            << error * 1000 << " mm, side " << m.side_m * 1000 << " mm, row error "
            << m.row_error_rms_px << " px\n";
  EXPECT_LT(error, kMaxHazardM);
  EXPECT_NEAR(m.side_m, kMarkerSideM, 0.1 * kMarkerSideM);
}

INSTANTIATE_TEST_SUITE_P(RenderedCell, MarkerCells, ::testing::Values(0, 1));

TEST(Marker, NamesTheMarkersSeenWhenTheIdIsMissing) {
  const SyntheticScene& s = cell(0);
  const MarkerLocation m = locate_marker(s.rig, s.left, s.right, 8);
  EXPECT_FALSE(m.ok);
  EXPECT_NE(m.refused.find("marker 8 (4x4_50) not found in the left and right views"),
            std::string::npos)
      << m.refused;
  EXPECT_NE(m.refused.find("left 7; right 7"), std::string::npos) << m.refused;
}

TEST(Marker, RefusesAWrongSize) {
  const SyntheticScene& s = cell(0);
  MarkerOptions o;
  o.side_m = 0.2;
  const MarkerLocation m = locate_marker(s.rig, s.left, s.right, kMarkerId, o);
  EXPECT_FALSE(m.ok);
  EXPECT_NE(m.refused.find("mm a side"), std::string::npos) << m.refused;
}

TEST(Marker, BadDictionaryAndIdAreOptionErrors) {
  EXPECT_THROW(aruco_dictionary_id("4x4_51"), OptionError);
  EXPECT_THROW(draw_marker_picture("4x4_50", 50, 100), OptionError);
  EXPECT_EQ(draw_marker_picture("4x4_50", 3, 100, 10).size(), cv::Size(120, 120));
}

TEST(FloorGeometry, PlaneFitOrientationOffsetAndDegenerateInput) {
  // The floor 1.5 m under a camera pitched 30 degrees down.
  const double t = 30.0 * CV_PI / 180.0;
  const cv::Vec3d n(0, -std::cos(t), std::sin(t));
  const cv::Vec3d u(1, 0, 0), v = n.cross(u);
  std::vector<cv::Vec3d> pts;
  for (int i = -3; i <= 3; ++i)
    for (int j = 1; j <= 5; ++j) pts.push_back(-1.5 * n + 0.3 * i * u + 0.4 * j * v);
  const PlaneFit f = fit_plane(pts);
  EXPECT_NEAR(f.plane[3], 1.5, 1e-9);
  EXPECT_LT(plane_angle_deg(f.plane, cv::Vec4d(n[0], n[1], n[2], 1.5)), 1e-6);
  EXPECT_NEAR(plane_tilt_deg(f.plane), 30.0, 1e-6);
  EXPECT_LT(f.rms_m, 1e-9);
  EXPECT_NEAR(offset_plane(f.plane, 0.1)[3], 1.4, 1e-9);
  EXPECT_THROW(fit_plane({{0, 0, 1}, {0, 0, 2}, {0, 0, 3}}), Error);
  EXPECT_THROW(fit_plane({{0, 0, 1}, {0, 1, 2}}), Error);
  // Triangulation round trip on a rectified rig.
  const Rig rig = make_rectified_rig({640, 480}, 500, {320, 240}, 0.1);
  const cv::Vec3d p(0.3, -0.2, 2.5);
  const cv::Point2d l(320 + 500 * p[0] / p[2], 240 + 500 * p[1] / p[2]);
  const cv::Point2d r(l.x - 500 * 0.1 / p[2], l.y);
  EXPECT_LT(cv::norm(triangulate_rectified(rig, l, r) - p), 1e-9);
  EXPECT_TRUE(std::isnan(triangulate_rectified(rig, l, l)[2]));
}

}  // namespace
}  // namespace headloc
