# Head pose from the head window's depth (and optionally intensity): features, PCA, three SVRs,
# kernel ridge, or a small network on the grey window (pose_net.h).
headloc_add_library(pose
  SOURCES src/pose_features.cc src/pose_estimator.cc src/pose_registration.cc src/pose_kernels.cc
          src/pose_net.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_objdetect opencv_ml)
# The fast kernels must round as their references do (pose_kernels.h): no fused multiply-add,
# also where -march=native (HEADLOC_NATIVE) allows one.
# pose_estimator.cc's fast standardisation and projection are compared bit for bit with their
# OpenCV references too.
set_source_files_properties(src/pose_kernels.cc src/pose_estimator.cc PROPERTIES COMPILE_OPTIONS
                            -ffp-contract=off)

# The network's training (pose_net_train.h) with dlib's DNN (Debian's libdlib-dev, installed by
# scripts/install-deps.sh): headloc-train-pose's --regressor cnn. Where dlib is missing the rest
# builds and runs (the estimator runs a trained network with its own forward pass).
find_package(dlib QUIET)
if(dlib_FOUND)
  # A training tool's library: neither installed nor exported (the CMake package and the .deb
  # carry no dlib).
  add_library(headloc_pose_train STATIC src/pose_net_train.cc)
  add_library(headloc::pose_train ALIAS headloc_pose_train)
  target_link_libraries(headloc_pose_train PUBLIC headloc::pose dlib::dlib)
  target_compile_definitions(headloc_pose_train PUBLIC HEADLOC_HAVE_DLIB=1)
  headloc_common_flags(headloc_pose_train)
else()
  message(STATUS "dlib not found: headloc-train-pose --regressor cnn is not built "
                 "(apt-get install libdlib-dev)")
endif()
