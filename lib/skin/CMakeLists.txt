headloc_add_library(skin
  SOURCES src/skin_model.cc src/skin_classifier.cc src/skin_data.cc src/skin_training.cc
          src/skin_draw.cc
  DEPS headloc::core opencv_core opencv_imgproc)
