headloc_add_app(headloc-train-skin
  SOURCES main.cc
  DEPS headloc::core headloc::skin Boost::program_options)
target_include_directories(headloc-train-skin PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/..)
