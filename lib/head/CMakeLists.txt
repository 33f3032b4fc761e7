headloc_add_library(head
  SOURCES src/head_locator.cc src/locate_pipeline.cc src/surface_fit.cc
  DEPS headloc::core headloc::stereo headloc::skin opencv_core opencv_imgproc opencv_objdetect)
