# The monitor program. Its pieces are a small library so that tests can call run_monitor_app().
add_library(headloc_monitor_app STATIC monitor_app.cc head_perception.cc commission.cc
                                      coverage_check.cc)
target_include_directories(headloc_monitor_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                                                      ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(headloc_monitor_app PUBLIC headloc::monitor headloc::head headloc::io
                                                 headloc::core headloc::calib headloc::stereo)
headloc_common_flags(headloc_monitor_app)

headloc_add_app(headloc-monitor
  SOURCES main.cc
  DEPS headloc_monitor_app headloc::cli Threads::Threads)
