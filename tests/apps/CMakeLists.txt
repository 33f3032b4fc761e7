# End-to-end tests of the programs in build/bin/: exit codes, messages and output files.
headloc_add_test(headloc_cli_test SOURCES headloc_cli_test.cc DEPS headloc::stereo)
add_dependencies(headloc_cli_test headloc)
