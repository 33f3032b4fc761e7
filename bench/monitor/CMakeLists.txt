# The walk-in replay generator the demo uses is in tools/ (built without Google Benchmark).

headloc_add_bench(monitor_bench
  SOURCES monitor_bench.cc
  DEPS headloc_monitor_app headloc::testing opencv_calib3d opencv_objdetect)

# The setup page's cost on the processing thread (headloc-monitor --setup).
headloc_add_bench(setup_bench
  SOURCES setup_bench.cc
  DEPS headloc_monitor_app)

# 30 minutes of monitor time through the run loop (memory, no event lost).
add_executable(monitor-soak monitor_soak.cc)
target_link_libraries(monitor-soak PRIVATE headloc_monitor_app headloc::monitor headloc::testing
                                           headloc::sequence_eval headloc::cli)
headloc_build_paths(monitor-soak)
headloc_common_flags(monitor-soak)

# How many cells one MQTT broker takes (docs/deployment.md): starts mosquitto on 127.0.0.1.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO_BENCH REQUIRED IMPORTED_TARGET libmosquitto)
add_executable(mqtt-fanin mqtt_fanin.cc)
target_link_libraries(mqtt-fanin PRIVATE headloc::monitor headloc::cli PkgConfig::MOSQUITTO_BENCH)
headloc_common_flags(mqtt-fanin)

# The partly-covered-lens check on rendered families, frame by frame (docs/monitor.md, "A lens
# partly covered"): the figures and the thresholds' choice.
add_executable(monitor-lens-eval lens_eval.cc)
target_link_libraries(monitor-lens-eval PRIVATE headloc::monitor headloc::sequence_eval headloc::testing
                                                 opencv_imgcodecs)
headloc_build_paths(monitor-lens-eval)
headloc_common_flags(monitor-lens-eval)

# The moved-camera check on rendered cells: every report seed, axis and angle, false raises, cost
# beside StereoBM (docs/monitor.md, "The moved-camera check").
add_executable(rig-check-eval rig_check_eval.cc)
target_link_libraries(rig-check-eval PRIVATE headloc::sequence_eval headloc::monitor
                                             headloc::testing headloc::core opencv_calib3d)
headloc_build_paths(rig-check-eval)
headloc_common_flags(rig-check-eval)
