# tinyobjloader reads the head meshes (OBJ); zlib decompresses the shipped .obj.gz files.
find_package(tinyobjloader REQUIRED)
find_package(ZLIB REQUIRED)
headloc_add_library(testing
  SOURCES src/synthetic_scene.cc src/scene_primitives.cc src/scene_people.cc src/scene_bodies.cc
          src/mesh_raster.cc src/head_mesh.cc src/head_truth.cc src/workcell_scene.cc
  DEPS headloc::core opencv_core opencv_imgproc Threads::Threads
  PRIVATE_DEPS tinyobjloader::tinyobjloader ZLIB::ZLIB)
