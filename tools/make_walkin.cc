// Renders a walk-in replay with lib/testing: a person walks from far away up to the hazard and
// back, optionally with some frames where the right camera is black. Writes a replay folder
// (frames/NNNN_left|right.<ext>, timestamps.csv at 30 fps, rig.yml) and truth.csv
// (frame,distance_m,x,y,z: the true floor distance from the hazard and the head centre, left
// rectified frame), and prints the hazard point for the config.
//
//   monitor-make-walkin --out DIR [--size 640x480] [--frames 90] [--black 40:42] [--ext .jpg]
//                       [--yaw 0] [--seed 1] [--empty 1] [--jpeg-quality 95] [--faces DIR]
// (--help lists them). The same options give the same frames every time.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"
#include "headloc/testing/synthetic_scene.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

const cv::Point2d kHazardFloor(0.3, 2.2);  // world floor position of the hazard, metres

struct Options {
  std::string out;
  std::string size = "640x480";
  int frames = 90;
  std::string black = "-1:-1";
  std::string ext = ".jpg";
  double yaw = 0.0;
  std::int64_t seed = 1;
  int empty = 0;
  int quality = 95;
  std::string faces = std::string(HEADLOC_SOURCE_DIR) + "/data/faces";
};

// Parses the command line; false when --help was printed.
bool parse_options(int argc, char** argv, Options& o) {
  namespace po = boost::program_options;
  po::options_description desc("options");
  desc.add_options()("help,h", "print this help")(
      "out", po::value(&o.out)->required(),
      "replay folder to write (frames/, timestamps.csv, rig.yml, truth.csv)")(
      "size", po::value(&o.size)->default_value(o.size), "image size WIDTHxHEIGHT")(
      "frames", po::value(&o.frames)->default_value(o.frames), "number of stereo pairs (>= 4)")(
      "black", po::value(&o.black)->default_value(o.black),
      "FIRST:LAST frames with a black right image (-1:-1: none)")(
      "ext", po::value(&o.ext)->default_value(o.ext), "image file extension (.jpg or .png)")(
      "yaw", app::value_with_default(&o.yaw), "the person's yaw, radians")(
      "seed", po::value(&o.seed)->default_value(o.seed), "render seed (same seed, same frames)")(
      "empty", po::value(&o.empty)->default_value(o.empty),
      "1: the empty cell (for --learn-background), 0: the walk-in")(
      "jpeg-quality", po::value(&o.quality)->default_value(o.quality), "JPEG quality 1..100")(
      "faces", po::value(&o.faces)->default_value(o.faces),
      "face photos (data/faces of the source tree)");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, "monitor-make-walkin --out DIR [options]"))
    return false;
  if (o.frames < 4)
    throw OptionError("--frames " + std::to_string(o.frames) + ": expected at least 4");
  if (o.empty != 0 && o.empty != 1)
    throw OptionError("--empty " + std::to_string(o.empty) + ": expected 0 or 1");
  if (o.quality < 1 || o.quality > 100)
    throw OptionError("--jpeg-quality " + std::to_string(o.quality) + ": expected 1..100");
  if (o.ext != ".jpg" && o.ext != ".png")
    throw OptionError("--ext " + o.ext + ": expected .jpg or .png");
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Options opt;
    if (!parse_options(argc, argv, opt)) return 0;
    const fs::path out = opt.out;
    int w = 0, h = 0;
    char tail = 0;
    if (std::sscanf(opt.size.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w < 64 || h < 48)
      throw OptionError("--size " + opt.size + ": expected WIDTHxHEIGHT, at least 64x48");
    int black0 = -1, black1 = -1;
    if (std::sscanf(opt.black.c_str(), "%d:%d%c", &black0, &black1, &tail) != 2)
      throw OptionError("--black " + opt.black + ": expected FIRST:LAST, e.g. 40:42");
    const int frames = opt.frames;
    const std::string& ext = opt.ext;
    const double yaw = opt.yaw;
    const auto seed = static_cast<std::uint64_t>(opt.seed);
    const bool empty = opt.empty == 1;  // the empty cell (background)
    const int quality = opt.quality;

    const SyntheticTextures tex = load_synthetic_textures(opt.faces);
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
