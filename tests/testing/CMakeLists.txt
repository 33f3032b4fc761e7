# zlib writes the .obj.gz the mesh test reads back.
find_package(ZLIB REQUIRED)
headloc_add_test(synthetic_scene_test
  SOURCES synthetic_scene_test.cc
  DEPS headloc::testing headloc::core opencv_imgcodecs)
headloc_add_test(workcell_scene_test
  SOURCES workcell_scene_test.cc
  DEPS headloc::testing headloc::core ZLIB::ZLIB)
