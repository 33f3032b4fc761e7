headloc_add_test(track_test
  SOURCES tracker_test.cc
  DEPS headloc::track headloc::core)
