headloc_add_library(testing
  SOURCES src/synthetic_scene.cc src/head_truth.cc
  DEPS headloc::core opencv_core opencv_imgproc Threads::Threads)
