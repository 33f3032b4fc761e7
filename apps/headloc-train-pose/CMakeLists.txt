if(TARGET headloc_pose_data)
  headloc_add_app(headloc-train-pose
    SOURCES main.cc
    DEPS headloc::pose_data headloc::pose headloc::testing headloc::core headloc::cli opencv_imgcodecs)
endif()
