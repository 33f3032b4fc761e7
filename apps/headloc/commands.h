// The sub-commands of the `headloc` program. Each takes the arguments after its name
// (argv[0] is the command name) and returns the process exit code; each prints its own --help.
#pragma once

namespace headloc::app {

int rectify_command(int argc, char** argv);
int disparity_command(int argc, char** argv);
int eval_disparity_command(int argc, char** argv);
int skin_command(int argc, char** argv);
int locate_command(int argc, char** argv);
int oak_command(int argc, char** argv);  // oak_command.cc

}  // namespace headloc::app
