// Where this build's source tree and programs are, for the tests, benchmarks and tools that read
// data/ or start a program (never for what is installed). Included into each such translation unit
// with -include by headloc_build_paths() (cmake/HeadlocHelpers.cmake); the paths themselves are
// in one generated source file of the build, so that no other file's command line or preprocessed
// text names a folder: ccache then shares objects between clones of the repository.
#pragma once

const char* headloc_source_dir();     // the source tree's root, absolute
const char* headloc_binary_dir();     // the build folder, absolute
const char* headloc_monitor_bin();    // <build>/bin/headloc-monitor
const char* headloc_calibrate_bin();  // <build>/bin/headloc-calibrate

#define HEADLOC_SOURCE_DIR (headloc_source_dir())
#define HEADLOC_BINARY_DIR (headloc_binary_dir())
#define HEADLOC_MONITOR_BIN (headloc_monitor_bin())
#define HEADLOC_CALIBRATE_BIN (headloc_calibrate_bin())
