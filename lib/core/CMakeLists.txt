find_package(JPEG REQUIRED)  # libjpeg(-turbo): the strict JPEG check of decode_image()
headloc_add_library(core
  SOURCES src/error.cc src/rig.cc src/pfm.cc src/image_io.cc src/atomic_file.cc src/stats.cc
          src/format.cc src/floor_geometry.cc
  DEPS opencv_core opencv_imgproc opencv_imgcodecs Eigen3::Eigen
  PRIVATE_DEPS JPEG::JPEG)

# headloc/core/version.h: the project's version (the one source: project(headloc VERSION ...))
# and, where the sources are a git checkout, `git describe` at configure time.
set(HEADLOC_GIT_DESCRIBE "")
find_package(Git QUIET)
if(GIT_FOUND)
  execute_process(COMMAND ${GIT_EXECUTABLE} describe --always --dirty
                  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                  OUTPUT_VARIABLE HEADLOC_GIT_DESCRIBE OUTPUT_STRIP_TRAILING_WHITESPACE
                  RESULT_VARIABLE git_result ERROR_QUIET)
  if(NOT git_result EQUAL 0)
    set(HEADLOC_GIT_DESCRIBE "")
  endif()
endif()
configure_file(version.h.in ${CMAKE_CURRENT_BINARY_DIR}/include/headloc/core/version.h @ONLY)
target_include_directories(headloc_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>)
