# The evaluation program (plain main) and the benchmark (Google Benchmark, OpenCV Haar peer).
add_executable(head_eval head_eval.cc)
target_link_libraries(head_eval PRIVATE headloc::head headloc::testing headloc::stereo headloc::skin)
headloc_build_paths(head_eval)
headloc_common_flags(head_eval)
headloc_add_bench(head_bench
  SOURCES head_bench.cc
  DEPS headloc::head headloc::testing headloc::stereo headloc::skin opencv_objdetect)
# What sensor and calibration effects do to the disparity and the head locator (plain main).
add_executable(sensor_effects_eval sensor_effects_eval.cc)
target_link_libraries(sensor_effects_eval PRIVATE headloc::head headloc::testing headloc::stereo
                                                  headloc::skin Boost::program_options)
target_include_directories(sensor_effects_eval PRIVATE ${PROJECT_SOURCE_DIR}/apps)
headloc_build_paths(sensor_effects_eval)
headloc_common_flags(sensor_effects_eval)
# Every output of the head locator in hexadecimal floats, to diff two builds (speed changes).
add_executable(head_fingerprint head_fingerprint.cc)
target_link_libraries(head_fingerprint PRIVATE headloc::head headloc::testing headloc::stereo
                                               headloc::skin)
headloc_build_paths(head_fingerprint)
headloc_common_flags(head_fingerprint)
