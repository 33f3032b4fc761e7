headloc_add_test(head_locator_test
  SOURCES head_locator_test.cc
  DEPS headloc::head headloc::testing headloc::skin)
