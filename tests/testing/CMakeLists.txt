headloc_add_test(synthetic_scene_test
  SOURCES synthetic_scene_test.cc
  DEPS headloc::testing headloc::core opencv_imgcodecs)
headloc_add_test(sensor_effects_test
  SOURCES sensor_effects_test.cc
  DEPS headloc::testing headloc::core opencv_video)
