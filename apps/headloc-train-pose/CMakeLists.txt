if(TARGET headloc_pose_data)
  set(train_pose_deps headloc::pose_data headloc::pose headloc::testing headloc::core headloc::cli
                      opencv_imgcodecs)
  # --regressor cnn (the default) trains the network with dlib where it is installed.
  if(TARGET headloc_pose_train)
    list(APPEND train_pose_deps headloc::pose_train)
  endif()
  headloc_add_app(headloc-train-pose SOURCES main.cc DEPS ${train_pose_deps})
endif()
