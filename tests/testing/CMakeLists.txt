# zlib writes the .obj.gz the mesh test reads back.
find_package(ZLIB REQUIRED)
headloc_add_test(synthetic_scene_test
  SOURCES synthetic_scene_test.cc
  DEPS headloc::testing headloc::core opencv_imgcodecs)
headloc_add_test(workcell_scene_test
  SOURCES workcell_scene_test.cc
  DEPS headloc::testing headloc::core ZLIB::ZLIB)
# Runs build/bin/headloc oak-import and reads the shipped clip (data/oak).
headloc_add_test(oak_import_test
  SOURCES oak_import_test.cc
  DEPS headloc::io headloc::stereo headloc::core opencv_features2d opencv_videoio
  LABELS no_asan)
add_dependencies(oak_import_test headloc)
# One scene to a folder (scene_folder.h) with a non-ICT mesh the test writes.
headloc_add_test(scene_folder_test
  SOURCES scene_folder_test.cc
  DEPS headloc::testing headloc::core opencv_imgproc)
# The head mesh options through the built programs (monitor-make-scene, headloc locate,
# monitor-make-sequence, pose_eval when the benchmarks are built).
if(TARGET monitor-make-scene AND TARGET monitor-make-sequence)
  find_package(nlohmann_json 3 REQUIRED)
  headloc_add_test(make_scene_cli_test
    SOURCES make_scene_cli_test.cc
    DEPS headloc::testing headloc::head headloc::stereo headloc::core opencv_imgproc
         nlohmann_json::nlohmann_json
    LABELS no_asan)
  add_dependencies(make_scene_cli_test monitor-make-scene monitor-make-sequence headloc)
  if(HEADLOC_BUILD_BENCH AND TARGET headloc_pose_data)  # bench/ comes after tests/
    add_dependencies(make_scene_cli_test pose_eval)
  endif()
endif()
# The soak's fast sensor noise against the renderer's model (fast_noise.h).
headloc_add_test(fast_noise_test
  SOURCES fast_noise_test.cc
  DEPS headloc::testing headloc::core)
headloc_add_test(sensor_effects_test
  SOURCES sensor_effects_test.cc
  DEPS headloc::testing headloc::core opencv_video)

if(TARGET headloc_sequence_eval)
  headloc_add_test(sequence_eval_test
    SOURCES sequence_eval_test.cc sequence_families_test.cc sequence_loop_test.cc
    DEPS headloc::sequence_eval headloc::testing headloc::io headloc::core opencv_imgproc)
endif()
