headloc_add_library(track
  SOURCES src/kalman_tracker.cc src/roi.cc
  DEPS headloc::core opencv_core Eigen3::Eigen)
