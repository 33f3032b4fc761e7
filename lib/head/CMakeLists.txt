find_package(nlohmann_json 3 REQUIRED)
# The shipped head verifier (models/head_verifier.yml) is compiled into the library: the locator's
# default decision needs no file at run time. Editing the model file re-runs the configure step.
set(_verifier_model ${PROJECT_SOURCE_DIR}/models/head_verifier.yml)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_verifier_model})
set(HEADLOC_SHIPPED_VERIFIER_PIECES "\"\"")
if(EXISTS ${_verifier_model})
  file(READ ${_verifier_model} _text)
  string(LENGTH "${_text}" _length)
  set(HEADLOC_SHIPPED_VERIFIER_PIECES "")
  foreach(_at RANGE 0 ${_length} 30000)
    string(SUBSTRING "${_text}" ${_at} 30000 _piece)
    string(APPEND HEADLOC_SHIPPED_VERIFIER_PIECES "R\"headloc_verifier(${_piece})headloc_verifier\",\n")
  endforeach()
endif()
configure_file(src/shipped_verifier.cc.in ${CMAKE_CURRENT_BINARY_DIR}/shipped_verifier.cc @ONLY)
headloc_add_library(head
  SOURCES src/head_locator.cc src/head_stages.cc src/silhouette.cc src/floor_fit.cc
    src/locate_pipeline.cc src/surface_fit.cc src/head_verifier.cc src/head_kernels.cc
    ${CMAKE_CURRENT_BINARY_DIR}/shipped_verifier.cc
  DEPS headloc::core headloc::stereo headloc::skin opencv_core opencv_imgproc opencv_objdetect Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
# The fast loops round as their references do (head_kernels.h, head_stages.h, silhouette.h): no
# fused multiply-add, also where -march=native (HEADLOC_NATIVE) allows one.
set_source_files_properties(src/head_stages.cc src/head_kernels.cc src/surface_fit.cc
                            src/silhouette.cc PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
