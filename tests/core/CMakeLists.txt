headloc_add_test(core_test SOURCES rig_test.cc pfm_test.cc image_io_test.cc stats_test.cc bits_test.cc
  DEPS headloc::core)
