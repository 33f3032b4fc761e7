find_package(yaml-cpp REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)

headloc_add_library(monitor
  SOURCES src/safety_state.cc src/zones.cc src/state_machine.cc src/faults.cc src/config.cc
          src/iso13855.cc src/foreground.cc src/monitor.cc src/event_log.cc
          src/mqtt_publisher.cc src/modbus_server.cc src/runner.cc src/metrics.cc
          src/live_view.cc src/view_server.cc src/rig_check.cc
  DEPS headloc::core headloc::io headloc::track opencv_core opencv_imgproc Threads::Threads
  PRIVATE_DEPS opencv_imgcodecs opencv_features2d opencv_calib3d opencv_highgui yaml-cpp
               PkgConfig::MOSQUITTO PkgConfig::MODBUS)
