find_package(nlohmann_json 3 REQUIRED)
headloc_add_library(head
  SOURCES src/head_locator.cc src/head_stages.cc src/silhouette.cc src/floor_fit.cc
    src/locate_pipeline.cc src/surface_fit.cc
  DEPS headloc::core headloc::stereo headloc::skin opencv_core opencv_imgproc opencv_objdetect Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
