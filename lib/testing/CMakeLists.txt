headloc_add_library(testing
  SOURCES src/synthetic_scene.cc src/head_truth.cc src/sensor_effects.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_calib3d opencv_imgcodecs Threads::Threads)
