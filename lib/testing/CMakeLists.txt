# tinyobjloader reads the head meshes (OBJ); zlib decompresses the shipped .obj.gz files;
# nlohmann-json writes and reads a scene folder's truth.json (scene_folder.h).
find_package(tinyobjloader REQUIRED)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
headloc_add_library(testing
  SOURCES src/synthetic_scene.cc src/scene_primitives.cc src/scene_people.cc src/scene_bodies.cc
          src/mesh_raster.cc src/head_mesh.cc src/head_truth.cc src/workcell_scene.cc
          src/sensor_effects.cc src/scene_folder.cc src/fast_noise.cc
  DEPS headloc::core opencv_core opencv_imgproc opencv_calib3d opencv_imgcodecs Threads::Threads
  PRIVATE_DEPS tinyobjloader::tinyobjloader ZLIB::ZLIB nlohmann_json::nlohmann_json)
# The fast noise's loops vectorise only when sqrt need not set errno (its argument is never
# negative) and float compares may be if-converted (nothing there reads errno or FP exceptions;
# the values computed are the same); no FMA contraction, so its AVX-512, AVX2 and baseline clones
# (and -march=native builds) compute the same floats.
set_source_files_properties(src/fast_noise.cc PROPERTIES COMPILE_OPTIONS
                            "-fno-math-errno;-fno-trapping-math;-ffp-contract=off")

# Scoring a monitor run (its status log) against a rendered sequence's truth: monitor_eval and the
# sequence tests. A library of its own: it needs the monitor's zones and states, the scenes do not.
if(TARGET headloc_monitor)
  find_package(nlohmann_json REQUIRED)
  headloc_add_library(sequence_eval
    SOURCES src/sequence_eval.cc src/sequence_families.cc src/sequence_loop.cc src/static_cell.cc
    DEPS headloc::testing headloc::monitor headloc::head headloc::stereo headloc::io headloc::core
         opencv_calib3d
    PRIVATE_DEPS nlohmann_json::nlohmann_json)
endif()

# Rendered head pose data (issue 13): the training program, pose_eval and the pose tests. A
# library of its own: it needs lib/pose's features and the disparity engine, the scenes do not.
if(TARGET headloc_pose AND TARGET headloc_head)
  headloc_add_library(pose_data
    SOURCES src/pose_data.cc
    DEPS headloc::testing headloc::pose headloc::head headloc::stereo headloc::core)
endif()
