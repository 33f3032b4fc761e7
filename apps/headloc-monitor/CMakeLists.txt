# The monitor program. Its pieces are a small library so that tests can call run_monitor_app().
add_library(headloc_monitor_app STATIC monitor_app.cc head_perception.cc commission.cc setup.cc
                                      coverage_check.cc)
target_include_directories(headloc_monitor_app PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                                                      ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(headloc_monitor_app PUBLIC headloc::monitor headloc::head headloc::pose
                                                 headloc::io headloc::core headloc::calib
                                                 headloc::stereo)
headloc_common_flags(headloc_monitor_app)

headloc_add_app(headloc-monitor
  SOURCES main.cc
  DEPS headloc_monitor_app headloc::cli Threads::Threads)

# The setup page's files (web/setup/, docs/commissioning.md "Setup page"): copied beside the
# programs, to build/share/headloc/setup where headloc-monitor looks from build/bin (as it does
# from /usr/bin to /usr/share/headloc/setup, installed by cmake/HeadlocInstall.cmake).
file(GLOB headloc_setup_files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/web/setup/*)
set(headloc_setup_out ${PROJECT_BINARY_DIR}/share/headloc/setup)
set(headloc_setup_copies "")
foreach(file ${headloc_setup_files})
  get_filename_component(name ${file} NAME)
  add_custom_command(OUTPUT ${headloc_setup_out}/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${file} ${headloc_setup_out}/${name}
    DEPENDS ${file} COMMENT "setup page: ${name}")
  list(APPEND headloc_setup_copies ${headloc_setup_out}/${name})
endforeach()
add_custom_target(headloc_setup_page ALL DEPENDS ${headloc_setup_copies})
add_dependencies(headloc-monitor headloc_setup_page)
