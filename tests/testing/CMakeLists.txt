headloc_add_test(synthetic_scene_test
  SOURCES synthetic_scene_test.cc
  DEPS headloc::testing headloc::core opencv_imgcodecs)
