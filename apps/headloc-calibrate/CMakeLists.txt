headloc_add_app(headloc-calibrate
  SOURCES main.cc live.cc
  DEPS headloc::calib headloc::core headloc::cli opencv_highgui opencv_videoio)
