// Renders the commissioning cell of docs/commissioning.md (tests/common/commissioning_cell.h: the
// camera 2.2 m high, pitched 25 degrees, a 9x6 chessboard of 0.1 m squares lying on the floor, an
// ArUco marker 4x4_50 id 7 of 0.3 m at the robot base, the robot at --robot-xy: by default 0.4 m
// left of the tests' cell, so that the stop zone of the config written here is in both cameras'
// view), so that every documented step can be run without a real cell:
//   DIR/board_left.png, DIR/board_right.png  the board on the floor (for headloc-calibrate)
//   DIR/replay/                              the empty cell with the marker (--learn-background,
//                                            --locate-hazard-marker), FRAMES pairs
//   DIR/rig.yml                              the rig as a calibration gives it: no floor
//   DIR/cell.yml                             a config whose hazard the marker step writes
//   DIR/truth.txt                            the renderer's floor plane and marker centre
//   DIR/people/                              with --person-frames N: N pairs of the same cell
//                                            with a person standing at --person-xy (the setup
//                                            page's test and screenshots)
//
//   monitor-make-commissioning --out DIR [--frames 10] [--person-frames 0 [--person-xy X,Y]]
//                              [--robot-xy X,Y]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "../tests/common/commissioning_cell.h"
#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"

namespace fs = std::filesystem;
using namespace headloc;

int main(int argc, char** argv) {
  return app::run_main("monitor-make-commissioning", [&] {
    std::string out;
    int frames = 10, person_frames = 0;
    std::string person_xy = "-0.4,3.3", robot_xy = "0.4,3.6";
    namespace po = boost::program_options;
    po::options_description desc("options");
    desc.add_options()("out", po::value(&out)->required(), "folder to write (created)")(
        "frames", po::value(&frames)->default_value(frames), "replay pairs of the empty cell")(
        "person-frames", po::value(&person_frames)->default_value(person_frames),
        "replay pairs of the cell with a person standing in it (DIR/people/; 0: none)")(
        "person-xy", po::value(&person_xy)->default_value(person_xy),
        "the person's feet on the floor, world metres X,Y (the camera's foot at 0,0, Y ahead)")(
        "robot-xy", po::value(&robot_xy)->default_value(robot_xy),
        "the marker at the robot's base, world metres X,Y (the robot's base 0.1 m right of and "
        "0.55 m behind it). 0.4,3.6: the stop zone is in view; 0.8,3.6 (the tests' cell, "
        "tests/common/commissioning_cell.h): the right image edge cuts it");
    po::variables_map vm;
    if (!app::parse_command_line(argc, argv, desc, vm,
                                 "monitor-make-commissioning --out DIR [--frames N]"))
      return 0;
    require_option(frames >= 1 && frames <= 1000, "--frames", std::to_string(frames), "1..1000");
    require_option(person_frames >= 0 && person_frames <= 1000, "--person-frames",
                   std::to_string(person_frames), "0..1000");
    cv::Point2d person;
    char tail = 0;
    require_option(std::sscanf(person_xy.c_str(), "%lf,%lf%c", &person.x, &person.y, &tail) == 2,
                   "--person-xy", person_xy, "X,Y in metres, e.g. -0.4,3.3");
    cv::Point2d robot;
    require_option(std::sscanf(robot_xy.c_str(), "%lf,%lf%c", &robot.x, &robot.y, &tail) == 2 &&
                       std::isfinite(robot.x) && std::isfinite(robot.y) && std::abs(robot.x) <= 5 &&
                       robot.y >= 1 && robot.y <= 8,
                   "--robot-xy", robot_xy, "X,Y in metres, |X| <= 5, Y in [1, 8], e.g. 0.8,3.6");
    testing_commission::CellOptions cell;
    cell.marker_xy = robot;
    const fs::path dir = out;
    fs::create_directories(dir);
    using namespace testing_commission;
    const SyntheticScene board = render_scene(cell_options(cell), textures());
    save_image(dir / "board_left.png", board.left);
    save_image(dir / "board_right.png", board.right);
    CellOptions empty = cell;
    empty.board = false;
    SyntheticSceneOptions o = cell_options(empty);
    ReplayRecorder rec(dir / "replay");
    cv::Vec3d marker;
    for (int i = 0; i < frames; ++i) {
      o.seed = 100 + static_cast<std::uint64_t>(i);
      const SyntheticScene s = render_scene(o, textures());
      marker = s.posters.back().center_left;
      rec.write(StereoFrame{s.left, s.right, 1000000000LL + i * 33333333LL,
                            1000000000LL + i * 33333333LL, "", 0, std::nullopt});
    }
    if (person_frames > 0) {
      SyntheticPerson p;
      p.floor_xy_m = person;
      o.people = {p};
      ReplayRecorder people(dir / "people");
      for (int i = 0; i < person_frames; ++i) {
        o.seed = 200 + static_cast<std::uint64_t>(i);
        const SyntheticScene s = render_scene(o, textures());
        people.write(StereoFrame{s.left, s.right, 2000000000LL + i * 33333333LL,
                                 2000000000LL + i * 33333333LL, "", 0, std::nullopt});
      }
    }
    Rig rig = board.rig;
    const cv::Vec4d floor = *rig.floor_plane;
    rig.floor_plane.reset();
    rig.camera_height.reset();
    write_rig(rig, dir / "rig.yml");
    std::ofstream(dir / "cell.yml")
        << "rig: rig.yml\nskin_model: " << HEADLOC_SOURCE_DIR << "/models/skin_default.yml\n"
        << "background: background.yml\n"
        << "hazard: [0, 0, 3]   # headloc-monitor --locate-hazard-marker 7 writes it\n"
        << "zones:\n"
        << "  - {name: approach, kind: warning, distance_m: 2.6}\n"
        << "  - {name: near, kind: slow, distance_m: 2.0}\n"
        << "  - {name: danger, kind: stop, distance_m: 1.6}\n";
    std::ofstream(dir / "truth.txt")
        << "floor_plane [" << fixed(floor[0], 6) << ", " << fixed(floor[1], 6) << ", "
        << fixed(floor[2], 6) << ", " << fixed(floor[3], 4) << "]\nmarker_center_left ["
        << fixed(marker[0], 4) << ", " << fixed(marker[1], 4) << ", " << fixed(marker[2], 4)
        << "]\n";
    std::printf(
        "wrote %s: board_left.png board_right.png replay/ (%d pairs) rig.yml cell.yml "
        "truth.txt%s\n",
        dir.string().c_str(), frames,
        person_frames > 0 ? (" people/ (" + std::to_string(person_frames) + " pairs)").c_str()
                          : "");
    return 0;
  });
}
