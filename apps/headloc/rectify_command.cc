// headloc rectify: rectify a raw stereo pair with a rig file.
#include <iostream>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/stereo/rectifier.h"

namespace headloc::app {

int rectify_command(int argc, char** argv) {
  po::options_description desc("headloc rectify options");
  std::string rig_path, left, right, out_left, out_right;
  desc.add_options()("help,h", "show this help")(
      "rig", po::value(&rig_path)->required(), "rig file (OpenCV YAML, see docs/file-formats.md)")(
      "left", po::value(&left)->required(), "raw left image")(
      "right", po::value(&right)->required(), "raw right image")(
      "out-left", po::value(&out_left)->required(), "rectified left image to write")(
      "out-right", po::value(&out_right)->required(), "rectified right image to write");
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc rectify --rig RIG --left L --right R --out-left OL "
                          "--out-right OR"))
    return 0;
  const Rectifier rectifier(read_rig(rig_path));
  const cv::Mat l = load_image(left), r = load_image(right);
  cv::Mat lr, rr;
  rectifier.rectify(l, r, lr, rr);
  save_image(out_left, lr);
  save_image(out_right, rr);
  std::cerr << "rectified " << describe(l) << " pair with " << rectifier.rig() << "\n";
  return 0;
}

}  // namespace headloc::app
