# End-to-end tests of the programs in build/bin/: exit codes, messages and output files.
headloc_add_test(headloc_cli_test SOURCES headloc_cli_test.cc DEPS headloc::stereo)
add_dependencies(headloc_cli_test headloc)

# Every program's --version, --help (with docs/architecture.md's exit statuses) and unknown
# options; bench tools when they were built.
headloc_add_test(programs_test SOURCES programs_test.cc DEPS headloc::cli)
foreach(program headloc headloc-calibrate headloc-train-skin headloc-monitor)
  if(TARGET ${program})  # HEADLOC_SKIP can leave a program out (a developer build may)
    add_dependencies(programs_test ${program})
  endif()
endforeach()
