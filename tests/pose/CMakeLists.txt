if(TARGET headloc_pose_data)
  # Features, model file and training on rendered heads (a few seconds in Release: no_asan for
  # the rendering tests, see the file).
  headloc_add_test(pose_test
    SOURCES pose_test.cc
    DEPS headloc::pose headloc::pose_data headloc::testing headloc::core
    LABELS no_asan)
  # The registration against the mean head (renders a few near views: no_asan).
  headloc_add_test(pose_registration_test
    SOURCES pose_registration_test.cc
    DEPS headloc::pose headloc::pose_data headloc::testing headloc::core
    LABELS no_asan)
  headloc_add_test(pose_features_test
    SOURCES pose_features_test.cc
    DEPS headloc::pose headloc::core)
  # The fast kernels against their references, to the bit (no rendering).
  headloc_add_test(pose_kernels_test
    SOURCES pose_kernels_test.cc
    DEPS headloc::pose headloc::core)
  # Its plain sums are the references of bit-exact kernels: no fused multiply-add here either.
  set_source_files_properties(pose_kernels_test.cc PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
endif()

# The pose network: forward passes, its file map, the network model; with dlib, the training.
set(pose_net_test_deps headloc::pose headloc::core)
if(TARGET headloc_pose_train)
  list(APPEND pose_net_test_deps headloc::pose_train)
endif()
headloc_add_test(pose_net_test SOURCES pose_net_test.cc DEPS ${pose_net_test_deps})

# headloc-train-pose end to end on a few persons (--networks, --combine, --huber): needs dlib.
if(TARGET headloc_pose_train AND TARGET headloc-train-pose)
  headloc_add_test(pose_train_cli_test
    SOURCES pose_train_cli_test.cc
    DEPS headloc::pose headloc::core
    LABELS no_asan)
  add_dependencies(pose_train_cli_test headloc-train-pose)
endif()
