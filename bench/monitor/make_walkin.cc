// Renders a walk-in replay with lib/testing: a person walks from far away up to the hazard and
// back, optionally with some frames where the right camera is black. Writes a replay folder
// (frames/NNNN_left|right.<ext>, timestamps.csv at 30 fps, rig.yml) and truth.csv
// (frame,distance_m,x,y,z: the true floor distance from the hazard and the head centre, left
// rectified frame), and prints the hazard point for the config.
//
//   monitor-make-walkin --out DIR [--size 640x480] [--frames 90] [--black 40:42] [--ext .jpg]
//                       [--yaw 0] [--seed 1] [--empty 1]
//                       [--jpeg-quality 95]
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/testing/synthetic_scene.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

const cv::Point2d kHazardFloor(0.3, 2.2);  // world floor position of the hazard, metres

std::string arg(int argc, char** argv, const std::string& name, const std::string& fallback) {
  for (int i = 1; i + 1 < argc; ++i)
    if (argv[i] == name) return argv[i + 1];
  return fallback;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const fs::path out = arg(argc, argv, "--out", "");
    if (out.empty()) throw OptionError("--out is required");
    int w = 640, h = 480;
    if (std::sscanf(arg(argc, argv, "--size", "640x480").c_str(), "%dx%d", &w, &h) != 2)
      throw OptionError("--size: expected WIDTHxHEIGHT");
    const int frames = std::stoi(arg(argc, argv, "--frames", "90"));
    int black0 = -1, black1 = -1;
    std::sscanf(arg(argc, argv, "--black", "-1:-1").c_str(), "%d:%d", &black0, &black1);
    const std::string ext = arg(argc, argv, "--ext", ".jpg");
    const double yaw = std::stod(arg(argc, argv, "--yaw", "0"));
    const auto seed = static_cast<std::uint64_t>(std::stoll(arg(argc, argv, "--seed", "1")));
    const bool empty = arg(argc, argv, "--empty", "0") == "1";  // the empty cell (background)
    const int quality = std::stoi(arg(argc, argv, "--jpeg-quality", "95"));

    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data" / "faces");
    SyntheticSceneOptions o;
    o.image_size = {w, h};
    o.focal_px = 0.75 * w;
    o.threads = 2;
    SyntheticBox robot;  // the robot's base beside the hazard
    robot.floor_xy_m = {kHazardFloor.x + 1.1, kHazardFloor.y + 0.4};
    robot.size_m = {0.6, 0.6, 1.0};
    o.boxes = {robot};
    SyntheticPerson at_hazard;
    at_hazard.floor_xy_m = kHazardFloor;
    o.people = {at_hazard};
    const SyntheticScene hz = render_scene(o, tex);
    const cv::Vec3d hazard = hz.heads[0].center_left;

    ReplayRecorder rec(out, ext);
    std::ofstream truth(out / "truth.csv");
    truth << "frame,distance_m,x,y,z,in_image\n";
    Rig rig;
    for (int i = 0; i < frames; ++i) {
      const int half = frames / 2;
      const double s = i < half ? static_cast<double>(i) / (half - 1)
                                : static_cast<double>(frames - 1 - i) / (frames - half - 1);
      SyntheticPerson p;
      p.floor_xy_m = {kHazardFloor.x - 0.2, kHazardFloor.y + 3.6 - 3.3 * s};  // 3.6 m to 0.36 m
      p.yaw_rad = yaw;
      p.face_index = 1;
      o.people = {p};
      if (empty) o.people.clear();
      o.seed = seed * 1000 + static_cast<std::uint64_t>(i);
      const SyntheticScene sc = render_scene(o, tex);
      rig = sc.rig;
      StereoFrame f;
      f.left = sc.left;
      f.right = (i >= black0 && i <= black1) ? cv::Mat::zeros(sc.right.size(), sc.right.type())
                                             : sc.right;
      f.t_left_ns = 1000000000LL + static_cast<std::int64_t>(i) * 33333333LL;
      f.t_right_ns = f.t_left_ns + 1000000;  // 1 ms skew
      const std::string name = rec.write(f);
      if (ext == ".jpg" && quality != 95) {  // smaller files for bundled data
        const std::vector<int> q = {cv::IMWRITE_JPEG_QUALITY, quality};
        cv::imwrite((out / "frames" / (name + "_left.jpg")).string(), f.left, q);
        cv::imwrite((out / "frames" / (name + "_right.jpg")).string(), f.right, q);
      }
      if (empty) continue;
      const cv::Vec3d c = sc.heads[0].center_left;
      truth << name << "," << cv::norm(p.floor_xy_m - kHazardFloor) << "," << c[0] << "," << c[1]
            << "," << c[2] << "," << (sc.heads[0].in_image ? 1 : 0) << "\n";
    }
    write_rig(rig, out / "rig.yml");
    std::cout << "wrote " << frames << " frames to " << out.string() << "\nhazard: [" << hazard[0]
              << ", " << hazard[1] << ", " << hazard[2] << "]\n";
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "monitor-make-walkin: error: " << e.what() << "\n";
    return 1;
  }
}
