// headloc: offline tools for recorded stereo data. `headloc COMMAND --help` for each command.
#include <cstring>
#include <iostream>
#include <string>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/error.h"

namespace {

struct Command {
  const char* name;
  const char* summary;
  int (*run)(int, char**);
};

constexpr Command kCommands[] = {
    {"rectify", "rectify a raw stereo pair with a rig file", headloc::app::rectify_command},
    {"disparity", "dense disparity (and depth, point cloud) of a stereo pair",
     headloc::app::disparity_command},
    {"eval-disparity", "score headloc, StereoBM and StereoSGBM on Middlebury scenes",
     headloc::app::eval_disparity_command},
    {"skin", "classify skin pixels with a trained model (or the rule)", headloc::app::skin_command},
    {"locate", "every head in a stereo pair with its 3D centre", headloc::app::locate_command},
    {"oak-import", "an OAK-D recording (videos, calib.json) as a replay folder with a rig",
     headloc::app::oak_command},
};

void usage(std::ostream& os) {
  os << "usage: headloc COMMAND [OPTIONS]\n       headloc --version\n\ncommands:\n";
  for (const Command& c : kCommands)
    os << "  " << c.name << std::string(16 - std::strlen(c.name), ' ') << c.summary << "\n";
  os << "\n`headloc COMMAND --help` describes a command's options.\n"
     << headloc::app::exit_status_text(headloc::app::standard_exit_statuses()) << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  using headloc::app::kExitBadInput;
  if (argc < 2) {
    usage(std::cerr);
    return kExitBadInput;
  }
  const std::string name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    usage(std::cout);
    return 0;
  }
  if (name == "--version") {
    std::cout << headloc::app::version_text("headloc");
    return 0;
  }
  for (const Command& c : kCommands)
    if (name == c.name)
      return headloc::app::run_main("headloc " + name, [&] { return c.run(argc - 1, argv + 1); });
  if (name[0] == '-')
    std::cerr << "headloc: unrecognised option '" << name << "' (see --help)\n\n";
  else
    std::cerr << "headloc: unknown command '" << name << "'\n\n";
  usage(std::cerr);
  return kExitBadInput;
}
