find_package(nlohmann_json 3 REQUIRED)
headloc_add_test(head_locator_test
  SOURCES head_locator_test.cc
  DEPS headloc::head headloc::testing headloc::skin)
headloc_add_test(locate_pipeline_test
  SOURCES locate_pipeline_test.cc
  DEPS headloc::head headloc::testing headloc::skin nlohmann_json::nlohmann_json)
# The command-line tests run the headloc program.
add_dependencies(locate_pipeline_test headloc)
headloc_add_test(surface_fit_test
  SOURCES surface_fit_test.cc
  DEPS headloc::head)
headloc_add_test(floor_fit_test
  SOURCES floor_fit_test.cc
  DEPS headloc::head headloc::testing)
headloc_add_test(head_stages_test
  SOURCES head_stages_test.cc
  DEPS headloc::head headloc::testing)
headloc_add_test(head_verifier_test
  SOURCES head_verifier_test.cc
  DEPS headloc::head)
# Rendered workcell scenes (a second or so each in Release): not under ASan.
headloc_add_test(head_workcell_test
  SOURCES head_workcell_test.cc
  DEPS headloc::head headloc::testing headloc::skin
  LABELS no_asan)
# The optimised verification loops against their references (head_kernels.h).
headloc_add_test(head_kernels_test
  SOURCES head_kernels_test.cc
  DEPS headloc::head)
# The faster measurement and search paths against their plain references (bit for bit).
headloc_add_test(head_fast_paths_test
  SOURCES head_fast_paths_test.cc
  DEPS headloc::head)
