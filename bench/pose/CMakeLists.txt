# The pose evaluation (plain main: trains depth-only and depth+intensity models on TRAIN
# identities, scores them and the shipped model on held-back ones) and the speed benchmark.
if(TARGET headloc_pose_data)
  add_executable(pose_eval pose_eval.cc)
  target_link_libraries(pose_eval PRIVATE headloc::pose_data headloc::pose headloc::testing
                                          headloc::core Boost::program_options)
  target_include_directories(pose_eval PRIVATE ${PROJECT_SOURCE_DIR}/apps)
  headloc_common_flags(pose_eval)
  # The learning curve (renders sample files once, then trains on subsets of persons and views).
  add_executable(pose_curve pose_curve.cc)
  target_link_libraries(pose_curve PRIVATE headloc::pose_data headloc::pose headloc::testing
                                           headloc::core Boost::program_options)
  target_include_directories(pose_curve PRIVATE ${PROJECT_SOURCE_DIR}/apps)
  headloc_common_flags(pose_curve)
  # The model-based registration against the mean head on rendered views (an experiment).
  add_executable(pose_register pose_register.cc)
  target_link_libraries(pose_register PRIVATE headloc::pose_data headloc::pose headloc::testing
                                              headloc::core Boost::program_options)
  headloc_common_flags(pose_register)
  # The pose network trained on sample files (docs/pose.md "Ninth pass", "Tenth pass"): where
  # the build has dlib (lib/pose's headloc_pose_train).
  if(TARGET headloc_pose_train)
    add_executable(pose_cnn pose_cnn.cc)
    target_link_libraries(pose_cnn PRIVATE headloc::pose_data headloc::pose_train headloc::pose
                                           headloc::testing headloc::core Boost::program_options)
    headloc_common_flags(pose_cnn)
  endif()
  headloc_add_bench(pose_bench
    SOURCES pose_bench.cc
    DEPS headloc::pose_data headloc::pose headloc::testing headloc::stereo headloc::head
         opencv_dnn)  # the network's peer
endif()
