find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
# sd_notify (READY=1, WATCHDOG=1) for the Type=notify systemd unit.
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

# The Modbus server is our own (modbus_server.cc); libmodbus is the tests' client only.
headloc_add_library(monitor
  SOURCES src/safety_state.cc src/zones.cc src/state_machine.cc src/faults.cc src/config.cc
          src/iso13855.cc src/foreground.cc src/monitor.cc src/event_log.cc
          src/mqtt_publisher.cc src/modbus_server.cc src/runner.cc src/metrics.cc
          src/live_view.cc src/view_server.cc src/replay_clock.cc src/capture_thread.cc
          src/watchdog.cc src/output_fanout.cc src/service_notify.cc src/rig_check.cc
          src/lens_check.cc
          src/separation.cc src/coverage.cc src/machine_volumes.cc src/attention.cc
  DEPS headloc::core headloc::io headloc::track opencv_core opencv_imgproc Threads::Threads
       nlohmann_json::nlohmann_json
  PRIVATE_DEPS opencv_imgcodecs opencv_features2d opencv_calib3d opencv_highgui yaml-cpp
               PkgConfig::MOSQUITTO PkgConfig::SYSTEMD)
