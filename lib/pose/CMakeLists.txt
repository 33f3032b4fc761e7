# Head pose from the head window's depth (and optionally intensity): features, PCA, three SVRs.
headloc_add_library(pose
  SOURCES src/pose_features.cc src/pose_estimator.cc src/pose_registration.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_objdetect opencv_ml)
