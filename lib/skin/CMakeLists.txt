headloc_add_library(skin
  SOURCES src/skin_model.cc src/skin_classifier.cc
  DEPS headloc::core opencv_core opencv_imgproc)
