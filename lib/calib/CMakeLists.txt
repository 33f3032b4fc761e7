find_package(Ceres REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

# Ceres and nlohmann-json stay private: no public header of headloc::calib includes them.
headloc_add_library(calib
  SOURCES src/board.cc src/image_pairs.cc src/stereo_calibration.cc src/rectification.cc
          src/report.cc src/outputs.cc src/calibrate_files.cc src/capture.cc src/synthetic.cc src/live_capture.cc
          src/floor_board.cc src/marker.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_calib3d opencv_aruco
  PRIVATE_DEPS Ceres::ceres nlohmann_json::nlohmann_json)
