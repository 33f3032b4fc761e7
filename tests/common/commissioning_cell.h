// The rendered cell of the commissioning tests (issue 15, docs/commissioning.md): the camera of
// the issue (2.2 m high, pitched 25 degrees, 640x480, f 560 px, baseline 0.12 m) over a floor with
// a 9x6 chessboard (0.1 m squares, 5 mm thick) lying on it, an ArUco marker (4x4_50 id 7, 0.3 m,
// flat on the floor) at the base of a robot (a box), and nothing else: the empty cell. The truth
// is the renderer's: the rig's floor plane and the marker's centre.
//
// The pictures are coarse on purpose (6 texels a square or a marker cell, a little coarser than the
// image's pixels there): the ray caster takes one ray per pixel, so a sharp picture would be
// aliased (every edge on whole pixels, left and right view quantised differently: 0.5-1 px of
// disparity error, measured); a bilinear coarse texture gives the smooth edges a lens and a pixel's
// area give a real camera.
#pragma once

#include "headloc/calib/board.h"
#include "headloc/calib/marker.h"
#include "headloc/testing/synthetic_scene.h"
#include "rendered_scenes.h"

namespace headloc::testing_commission {

inline constexpr int kMarkerId = 7;
inline constexpr double kMarkerSideM = 0.3;
inline constexpr double kBoardThicknessM = 0.005;

inline BoardSpec floor_board() { return BoardSpec{9, 6, 0.1}; }

inline const SyntheticTextures& textures() { return testing_scenes::face_textures(); }

struct CellOptions {
  bool board = true;                // the chessboard on the floor
  bool marker = true;               // the marker at the robot base
  cv::Point2d board_xy{-0.7, 3.0};  // world floor position of the board's centre, metres
  cv::Point2d marker_xy{0.8, 3.6};  // and of the marker's
  double board_yaw_rad = 0.1;
  std::uint64_t seed = 1;
};

inline SyntheticSceneOptions cell_options(const CellOptions& c = {}) {
  SyntheticSceneOptions o = testing_scenes::workcell_camera();
  o.seed = c.seed;
  SyntheticBox robot;  // the robot's base, behind the marker
  robot.floor_xy_m = {c.marker_xy.x + 0.1, c.marker_xy.y + 0.55};
  robot.size_m = {0.5, 0.5, 0.8};
  robot.texture_index = 3;  // not the floor's photo
  o.boxes = {robot};
  if (c.board) {
    const BoardSpec b = floor_board();
    SyntheticPoster board;
    board.flat = true;
    board.picture = draw_chessboard_picture(b, 6, 1);
    board.width_m = (b.cols + 3) * b.square_m;
    board.height_m = (b.rows + 3) * b.square_m;
    board.thickness_m = kBoardThicknessM;
    board.bottom_m = 0;
    board.floor_xy_m = c.board_xy;
    board.yaw_rad = c.board_yaw_rad;
    o.posters.push_back(board);
  }
  if (c.marker) {
    SyntheticPoster marker;
    marker.flat = true;
    // 0.3 m of marker (6 cells of 6 texels) in a 0.05 m white margin (6 texels).
    marker.picture = draw_marker_picture("4x4_50", kMarkerId, 36, 6);
    marker.width_m = marker.height_m = kMarkerSideM + 0.1;
    marker.thickness_m = 0.002;
    marker.bottom_m = 0;
    marker.floor_xy_m = c.marker_xy;
    o.posters.push_back(marker);
  }
  return o;
}

}  // namespace headloc::testing_commission
