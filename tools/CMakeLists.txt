# Data generators that need neither GoogleTest nor Google Benchmark (the demo, docs and package
# tests use them). Not installed: they read data/faces from the source tree by default.
if(TARGET headloc_testing AND TARGET headloc_io)
  # The walk-in replay: a rendered person walks up to the hazard and back (scripts/demo.sh).
  headloc_add_app(monitor-make-walkin
    SOURCES make_walkin.cc
    DEPS headloc::testing headloc::io headloc::core opencv_imgcodecs Boost::program_options)
  target_include_directories(monitor-make-walkin PRIVATE ${PROJECT_SOURCE_DIR}/apps)
  headloc_build_paths(monitor-make-walkin)
endif()

# One workcell scene with its truth, wearing any head mesh (docs/head.md, "One scene to a folder").
if(TARGET headloc_testing)
  headloc_add_app(monitor-make-scene
    SOURCES make_scene.cc
    DEPS headloc::testing headloc::core headloc::cli)
  headloc_build_paths(monitor-make-scene)
endif()

# The monitor measured as sequences (docs/monitor.md, "Sequences"): monitor-make-sequence renders a
# scenario family with its truth, monitor_eval scores status logs against it.
if(TARGET headloc_sequence_eval)
  find_package(nlohmann_json REQUIRED)
  headloc_add_app(monitor-make-sequence
    SOURCES make_sequence.cc
    DEPS headloc::sequence_eval headloc::testing headloc::io headloc::core headloc::cli)
  headloc_build_paths(monitor-make-sequence)
  headloc_add_app(monitor_eval
    SOURCES monitor_eval.cc
    DEPS headloc::sequence_eval headloc::testing headloc::monitor headloc::core headloc::cli
         nlohmann_json::nlohmann_json)
endif()

# The commissioning cell of docs/commissioning.md: a board on the floor, a marker at the robot base.
if(TARGET headloc_testing AND TARGET headloc_io AND TARGET headloc_calib)
  headloc_add_app(monitor-make-commissioning
    SOURCES make_commissioning.cc
    DEPS headloc::calib headloc::testing headloc::io headloc::core headloc::cli)
  headloc_build_paths(monitor-make-commissioning)
endif()

# The coverage map against the renderer's truth (docs/commissioning.md, "The coverage map"): the
# documented steps through run_monitor_app, then the map and the ray-cast truth per floor cell.
if(TARGET headloc_testing AND TARGET headloc_monitor_app)
  headloc_add_app(monitor-coverage-eval
    SOURCES coverage_eval.cc
    DEPS headloc_monitor_app headloc::calib headloc::testing headloc::io headloc::core
         headloc::cli)
  headloc_build_paths(monitor-coverage-eval)
endif()
