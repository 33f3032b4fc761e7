headloc_add_test(synthetic_scene_test
  SOURCES synthetic_scene_test.cc
  DEPS headloc::testing headloc::core opencv_imgcodecs)
headloc_add_test(sensor_effects_test
  SOURCES sensor_effects_test.cc
  DEPS headloc::testing headloc::core opencv_video)

if(TARGET headloc_sequence_eval)
  headloc_add_test(sequence_eval_test
    SOURCES sequence_eval_test.cc sequence_families_test.cc
    DEPS headloc::sequence_eval headloc::testing headloc::io headloc::core opencv_imgproc)
endif()
