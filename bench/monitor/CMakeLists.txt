# The walk-in replay generator (lib/testing) used by the monitor benchmark and the demo data.
add_executable(monitor-make-walkin make_walkin.cc)
target_link_libraries(monitor-make-walkin PRIVATE headloc::testing headloc::io headloc::core opencv_imgcodecs)
target_compile_definitions(monitor-make-walkin PRIVATE HEADLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
headloc_common_flags(monitor-make-walkin)

headloc_add_bench(monitor_bench
  SOURCES monitor_bench.cc
  DEPS headloc_monitor_app headloc::testing opencv_calib3d opencv_objdetect)

# 30 minutes of monitor time through the run loop (memory, no event lost).
add_executable(monitor-soak monitor_soak.cc)
target_link_libraries(monitor-soak PRIVATE headloc_monitor_app headloc::monitor headloc::testing)
target_compile_definitions(monitor-soak PRIVATE HEADLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
headloc_common_flags(monitor-soak)
