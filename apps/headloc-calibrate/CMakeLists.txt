headloc_add_app(headloc-calibrate
  SOURCES main.cc live.cc
  DEPS headloc::calib headloc::core Boost::program_options opencv_highgui opencv_videoio)
target_include_directories(headloc-calibrate PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
