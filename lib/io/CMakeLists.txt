headloc_add_library(io
  SOURCES src/frame_source.cc src/replay.cc src/v4l2.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_imgcodecs)
