find_package(yaml-cpp REQUIRED)

headloc_add_test(calib_unit_test
  SOURCES board_test.cc capture_test.cc synthetic_calibration_test.cc live_capture_test.cc
  DEPS headloc::calib headloc::core)

# Real chessboard pairs (data/calib): detection of 42 pairs is slow under ASan, so the ASan pass
# skips it; the Release pass runs it.
headloc_add_test(calib_real_test
  SOURCES real_calibration_test.cc live_capture_real_test.cc
  DEPS headloc::calib headloc::core opencv_calib3d yaml-cpp
  LABELS no_asan)

# The headloc-calibrate program on bad input (runs the built binary).
headloc_add_test(calib_cli_test
  SOURCES cli_test.cc
  DEPS headloc::calib headloc::core opencv_imgcodecs)
add_dependencies(calib_cli_test headloc-calibrate)

# Commissioning a rendered cell: the floor from a board lying on it, the hazard from an ArUco
# marker (issue 15; the cell is tests/common/commissioning_cell.h). Rendering and a board search
# of a whole image without a board (3 s) are slow under ASan: Release pass only.
find_package(nlohmann_json 3 REQUIRED)
headloc_add_test(commissioning_test
  SOURCES commissioning_test.cc
  DEPS headloc::calib headloc::testing headloc::core nlohmann_json::nlohmann_json
  LABELS no_asan)
