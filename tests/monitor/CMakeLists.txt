headloc_add_test(monitor_unit_test
  SOURCES config_test.cc state_machine_test.cc faults_test.cc
  DEPS headloc::monitor headloc::core)
