find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)

headloc_add_test(monitor_unit_test
  SOURCES config_test.cc state_machine_test.cc faults_test.cc foreground_test.cc zones_test.cc
          metrics_test.cc replay_clock_test.cc lens_check_test.cc coverage_test.cc
          machine_volumes_test.cc attention_test.cc
  DEPS headloc::monitor headloc::core)

# Real mosquitto broker and mbpoll / libmodbus client on 127.0.0.1 (started by the fixtures).
# "threaded": also run under ThreadSanitizer (scripts/build.sh tsan).
headloc_add_test(monitor_outputs_test
  SOURCES outputs_test.cc
  DEPS headloc::monitor headloc::core PkgConfig::MOSQUITTO PkgConfig::MODBUS
  LABELS threaded)

# A rendered walk-in through the replay folder, the run loop and the logs. Rendering under ASan
# takes a minute per test process, so the ASan pass skips it; the Release pass runs it.
headloc_add_test(monitor_walkin_test
  SOURCES walkin_test.cc lens_sequence_test.cc
  DEPS headloc::monitor headloc::sequence_eval headloc::testing headloc::io headloc::core
  LABELS no_asan)

# The program: run_monitor_app on a rendered replay (real pipeline) and the binary on bad input.
# Rendering and the real pipeline are slow under ASan: Release pass only.
headloc_add_test(monitor_app_test
  SOURCES app_test.cc
  DEPS headloc_monitor_app headloc::testing headloc::io headloc::core
  LABELS no_asan)
add_dependencies(monitor_app_test headloc-monitor)

headloc_add_test(monitor_runner_test
  SOURCES runner_test.cc recovery_test.cc run_parts_test.cc service_notify_test.cc
  DEPS headloc::monitor headloc::core headloc::io opencv_imgcodecs PkgConfig::MODBUS
  LABELS threaded)

# The live view's picture and thread, and its HTTP server with a real client on 127.0.0.1.
find_package(nlohmann_json REQUIRED)
headloc_add_test(monitor_view_test
  SOURCES live_view_test.cc view_server_test.cc
  DEPS headloc::monitor headloc::core opencv_imgcodecs nlohmann_json::nlohmann_json
  LABELS threaded)

# The attack suite (docs/safety.md, "What the attack suite covers"): each attack_*_test.cc attacks
# the monitor as a plant engineer or an intruder would, on 127.0.0.1 only, bounded in count and
# time, and asserts the state per frame (never less strict than the truth demands) and that the
# status log keeps flowing. Labels "attack" and "threaded" (the ThreadSanitizer pass runs them too).
file(GLOB attack_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/attack_*_test.cc)
if(attack_sources)
  headloc_add_test(monitor_attack_test
    SOURCES ${attack_sources}
    DEPS headloc_monitor_app headloc::monitor headloc::testing headloc::io headloc::core
         opencv_imgcodecs PkgConfig::MOSQUITTO PkgConfig::MODBUS nlohmann_json::nlohmann_json
    LABELS attack threaded)
  add_dependencies(monitor_attack_test headloc-monitor)
endif()

# Issue 12 item 5: one replay through the real program twice, once with every core kept busy; the
# status logs must be byte-identical. Runs the real head pipeline (slow under ASan; under TSan its
# OpenCV/TBB loops look like races, as for AttackFrames): the Release pass runs it.
headloc_add_test(monitor_replay_determinism_test
  SOURCES replay_determinism_test.cc
  DEPS headloc::testing headloc::io headloc::core
  LABELS no_asan threaded no_tsan)
add_dependencies(monitor_replay_determinism_test headloc-monitor)
# The moved-camera check (rig_moved) and background re-learning on rendered cells with the real SAD
# engine; rendering is slow under ASan: Release pass only.
headloc_add_test(monitor_rig_test
  SOURCES rig_check_test.cc
  DEPS headloc::sequence_eval headloc::monitor headloc::testing headloc::core opencv_features2d
  LABELS no_asan)

# Background re-learning on command: a libmodbus client, a real mosquitto broker, a raised signal.
headloc_add_test(monitor_relearn_test
  SOURCES relearn_test.cc
  DEPS headloc::monitor headloc::core headloc::io PkgConfig::MOSQUITTO PkgConfig::MODBUS
  LABELS threaded)

# Commissioning (issue 15): the floor from the learned background and the hazard from an ArUco
# marker, through run_monitor_app on rendered replays (the real pipeline: Release pass only).
headloc_add_test(monitor_commission_test
  SOURCES commission_test.cc
  DEPS headloc_monitor_app headloc::calib headloc::testing headloc::io headloc::core
  LABELS no_asan)

# The monitor on a real camera (data/oak, docs/monitor.md "A real camera: the OAK-D recording"):
# the learned background and presence on measured disparities, through run_monitor_app and the
# real pipeline at 1280x800 (Release pass only).
headloc_add_test(monitor_oak_test
  SOURCES oak_monitor_test.cc
  DEPS headloc_monitor_app headloc::monitor headloc::core opencv_imgcodecs
       nlohmann_json::nlohmann_json
  LABELS no_asan)

# The coverage map (issue 15 item 5): on a rendered cell against the renderer's truth, through
# run_monitor_app (the real pipeline: Release pass only), and the start-up check.
headloc_add_test(monitor_coverage_test
  SOURCES coverage_app_test.cc
  DEPS headloc_monitor_app headloc::testing headloc::io headloc::core opencv_imgcodecs
  LABELS no_asan)

# The ISO/TS 15066 separation distance: the formula, the robot speed input, the config section and
# the monitor's per-frame demand on synthetic approaches.
headloc_add_test(monitor_separation_test
  SOURCES separation_test.cc
  DEPS headloc::monitor headloc::core)
# The same end to end: a rendered approach through the run loop, a Modbus server and mbpoll
# writing the robot speed as a PLC would. Rendering is slow under ASan: Release pass only.
headloc_add_test(monitor_separation_run_test
  SOURCES separation_run_test.cc
  DEPS headloc::monitor headloc::testing headloc::io headloc::core nlohmann_json::nlohmann_json
  LABELS no_asan)

# The setup page end to end in a real headless browser (issue 15 item 3): Debian's chromium driven
# over the DevTools protocol by tests/monitor/setup_browser_test.py (python3-websocket; the
# system's python3, which has Debian's modules). SKIPPED (exit 77) only when chromium or
# python3-websocket is missing: scripts/install-deps.sh installs both. It starts the programs
# and a browser, about 10 s: Release pass only (no_asan), label "browser".
find_program(HEADLOC_SYSTEM_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT HEADLOC_SYSTEM_PYTHON3)
  find_program(HEADLOC_SYSTEM_PYTHON3 NAMES python3)
endif()
if(HEADLOC_SYSTEM_PYTHON3 AND TARGET headloc-monitor AND TARGET monitor-make-commissioning)
  add_test(NAME monitor_setup_browser
           COMMAND ${HEADLOC_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/setup_browser_test.py
                   --build ${PROJECT_BINARY_DIR}
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(monitor_setup_browser PROPERTIES LABELS "no_asan;browser"
                       SKIP_RETURN_CODE 77 TIMEOUT 240)
endif()

# The setup page's server side (apps/headloc-monitor/setup.h): its JSON parser on malformed
# bodies, the config written only when it would start, the bird's-eye map, the clicked point.
headloc_add_test(monitor_setup_test
  SOURCES setup_test.cc
  DEPS headloc_monitor_app headloc::monitor headloc::core nlohmann_json::nlohmann_json)

# Machine volumes end to end: rendered machine_parts and child families through the run loop with
# the renderer's disparity (rendering is slow under ASan: Release pass only).
headloc_add_test(monitor_machine_volumes_run_test
  SOURCES machine_volumes_run_test.cc
  DEPS headloc::monitor headloc::sequence_eval headloc::testing headloc::io headloc::core
  LABELS no_asan)

# Attention (issue 13 item 4) on rendered held-back faces with the shipped pose model: the
# program's pose step, the tracker's pose and the judgement. Rendering and the SAD engine are slow
# under ASan: Release pass only.
if(TARGET headloc_pose_data)
  headloc_add_test(monitor_attention_pose_test
    SOURCES attention_pose_test.cc
    DEPS headloc_monitor_app headloc::pose headloc::pose_data headloc::testing headloc::stereo
         headloc::head headloc::core
    LABELS no_asan)
endif()

# monitor-soak --family (a scenario family rendered in memory through the real pipeline, scored
# per hour) through the built programs. bench/ comes after tests/: the dependency is by name.
if(HEADLOC_BUILD_BENCH AND TARGET headloc_sequence_eval)
  find_package(nlohmann_json 3 REQUIRED)
  headloc_add_test(monitor_soak_family_test
    SOURCES soak_family_test.cc
    DEPS headloc::sequence_eval headloc::monitor headloc::core nlohmann_json::nlohmann_json
    LABELS no_asan)
  add_dependencies(monitor_soak_family_test monitor-soak headloc-monitor monitor-make-sequence)
endif()
