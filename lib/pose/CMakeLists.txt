# Head pose from the head window's depth (and optionally intensity): features, PCA, three SVRs.
headloc_add_library(pose
  SOURCES src/pose_features.cc src/pose_estimator.cc src/pose_registration.cc src/pose_kernels.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_objdetect opencv_ml)
# The fast kernels must round as their references do (pose_kernels.h): no fused multiply-add,
# also where -march=native (HEADLOC_NATIVE) allows one.
# pose_estimator.cc's fast standardisation and projection are compared bit for bit with their
# OpenCV references too.
set_source_files_properties(src/pose_kernels.cc src/pose_estimator.cc PROPERTIES COMPILE_OPTIONS
                            -ffp-contract=off)
