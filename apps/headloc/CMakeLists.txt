headloc_add_app(headloc
  SOURCES main.cc rectify_command.cc disparity_command.cc eval_disparity_command.cc skin_command.cc locate_command.cc
  DEPS headloc::core headloc::stereo headloc::skin headloc::head headloc::cli)
target_include_directories(headloc PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
