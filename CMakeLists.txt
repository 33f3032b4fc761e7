cmake_minimum_required(VERSION 3.20)
project(headloc VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Stereo head locator and robot-workcell safety monitor")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HEADLOC_WERROR "Treat warnings as errors" OFF)
option(HEADLOC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(HEADLOC_TSAN "Build with ThreadSanitizer (-O1; use a Debug build)" OFF)
option(HEADLOC_NATIVE "Tune for the build machine (-march=native); off gives portable AVX2 kernels with runtime dispatch" OFF)
set(HEADLOC_SKIP "" CACHE STRING "Folders of lib/, apps/, tests/, bench/ to leave out (developer aid), e.g. 'calib;headloc-calibrate'")
option(HEADLOC_BUILD_TESTS "Build the tests" ${PROJECT_IS_TOP_LEVEL})
option(HEADLOC_BUILD_BENCH "Build the benchmarks" ${PROJECT_IS_TOP_LEVEL})
option(HEADLOC_BUILD_TOOLS "Build the data generators in tools/ (the demo's walk-in replay)" ON)
option(HEADLOC_INSTALL "Install rules, the CMake package, headloc.pc and the Debian package" ON)
option(HEADLOC_PCH "Precompile the heavy third-party headers (OpenCV, GoogleTest); experimental, see cmake/HeadlocHelpers.cmake" OFF)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

if(HEADLOC_SANITIZE AND HEADLOC_TSAN)
  message(FATAL_ERROR "HEADLOC_SANITIZE and HEADLOC_TSAN exclude each other (ThreadSanitizer cannot "
                      "share a program with AddressSanitizer): turn one off")
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(HeadlocHelpers)

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d objdetect highgui videoio
             aruco)  # aruco: libopencv-contrib-dev (hazard markers, lib/calib/marker.h)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(Boost REQUIRED COMPONENTS program_options)

add_subdirectory(lib)
add_subdirectory(apps)
if(HEADLOC_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(HEADLOC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  # What the sanitizer passes of scripts/test.sh build (headloc_add_test fills them): every test
  # not labelled "no_asan", and every test labelled "threaded".
  add_custom_target(asan_tests)
  add_custom_target(threaded_tests)
  add_subdirectory(tests)
endif()
if(HEADLOC_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
if(HEADLOC_INSTALL)
  include(HeadlocInstall)  # programs, models, unit, docs; headlocConfig.cmake, headloc.pc; CPack
endif()
