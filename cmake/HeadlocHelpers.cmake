# Small helpers so every module, app, test and benchmark is declared the same way.

set(HEADLOC_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wdouble-promotion -Wformat=2)

function(headloc_common_flags target)
  target_compile_options(${target} PRIVATE ${HEADLOC_WARNINGS})
  if(HEADLOC_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(HEADLOC_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
  if(HEADLOC_SANITIZE)
    target_compile_options(${target} PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer
                                             -fno-sanitize-recover=undefined)
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endif()
  if(HEADLOC_TSAN)
    # -O1: ThreadSanitizer runs several times slower than plain code; -O0 on top of that makes the
    # threaded tests too slow for CI, -O1 keeps the stacks readable (sources that ask for more,
    # like the SAD kernels, still get it: their options come later on the command line).
    target_compile_options(${target} PRIVATE -fsanitize=thread -fno-omit-frame-pointer -O1)
    target_link_options(${target} PRIVATE -fsanitize=thread)
  endif()
endfunction()

# headloc_add_library(module SOURCES a.cc b.cc DEPS headloc::core ... [PRIVATE_DEPS ...])
# builds headloc_<module> with the alias headloc::<module>; headers live in
# lib/<module>/include/headloc/<module>/ and are included as "headloc/<module>/x.h".
function(headloc_add_library module)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  set(target headloc_${module})
  add_library(${target} STATIC ${ARG_SOURCES})
  add_library(headloc::${module} ALIAS ${target})
  # Generated headers (e.g. a configured version.h) go to <build>/lib/<module>/include/.
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_link_libraries(${target} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  # Installed and exported as headloc::<module> (cmake/HeadlocInstall.cmake, headlocConfig.cmake).
  set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE ON EXPORT_NAME ${module})
  headloc_common_flags(${target})
  headloc_precompile(${target})
  if(HEADLOC_INSTALL)
    install(TARGETS ${target} EXPORT headlocTargets
            ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev
            LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev)
    install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT dev
            FILES_MATCHING PATTERN "*.h")
    install(DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
            COMPONENT dev OPTIONAL FILES_MATCHING PATTERN "*.h")
  endif()
endfunction()

# headloc_add_app(name SOURCES main.cc DEPS ...): a program in build/bin/.
function(headloc_add_app name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  headloc_common_flags(${name})
endfunction()

# headloc_add_test(name SOURCES x_test.cc DEPS ... [LABELS a;b]): a GoogleTest program registered
# with CTest. Tests run from the source tree's root so that data/ paths resolve. Labels used:
#   no_asan   too slow under AddressSanitizer; the Release pass runs it (the target `asan_tests`
#             builds every test without this label: what the ASan pass runs)
#   threaded  runs threads of our own: the ThreadSanitizer pass (scripts/build.sh tsan) builds and
#             runs it; the target `threaded_tests` builds every such test
#   no_tsan   threaded, but too slow under ThreadSanitizer: the tsan pass leaves it out (none today)
#   attack    the attack suite (docs/safety.md)
function(headloc_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE HEADLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             HEADLOC_BINARY_DIR="${PROJECT_BINARY_DIR}")
  headloc_common_flags(${name})
  headloc_precompile(${name} TEST)
  include(GoogleTest)
  gtest_discover_tests(${name} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} DISCOVERY_TIMEOUT 60
                       TEST_LIST ${name}_TESTS)
  # The labels go on the discovered tests from a file CTest reads after them: given to
  # gtest_discover_tests(PROPERTIES LABELS a;b), a second label became a property name of its own
  # and the tests carried only the first.
  if(ARG_LABELS)
    set(labels_file ${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake)
    file(WRITE ${labels_file} "if(${name}_TESTS)\n  set_tests_properties(\${${name}_TESTS} "
                              "PROPERTIES LABELS \"${ARG_LABELS}\")\nendif()\n")
    set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${labels_file})
  endif()
  if(NOT "no_asan" IN_LIST ARG_LABELS)
    add_dependencies(asan_tests ${name})
  endif()
  if("threaded" IN_LIST ARG_LABELS)
    add_dependencies(threaded_tests ${name})
  endif()
endfunction()

# headloc_add_bench(name SOURCES x_bench.cc DEPS ...): a Google Benchmark program.
function(headloc_add_bench name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} benchmark::benchmark)
  target_compile_definitions(${name} PRIVATE HEADLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  headloc_common_flags(${name})
endfunction()

# headloc_precompile(target [TEST]): with HEADLOC_PCH, the target's sources get the heavy
# third-party headers precompiled once: every library reuses the PCH of headloc_pch_lib, every
# test program that of headloc_pch_test (GoogleTest on top). Reuse needs the same compile flags:
# both come from headloc_common_flags, the libraries' with -fPIC. Most of a test's or module's
# compile time was parsing OpenCV's core.hpp and gtest.h again for each of its ~120 files.
# Off by default: GCC 12 then reports a false -Warray-bounds (std::string's memcpy inlined into
# lib/monitor/src/faults.cc), an error with HEADLOC_WERROR; not yet checked on every target.
set(HEADLOC_PCH_HEADERS <algorithm> <cmath> <cstdint> <filesystem> <functional> <map> <memory>
    <optional> <string> <vector> <opencv2/core.hpp> <opencv2/imgproc.hpp>)
function(headloc_precompile target)
  if(NOT HEADLOC_PCH)
    return()
  endif()
  if("TEST" IN_LIST ARGN)
    set(pch headloc_pch_test)
  else()
    set(pch headloc_pch_lib)
  endif()
  if(NOT TARGET ${pch})
    set(src ${PROJECT_BINARY_DIR}/${pch}.cc)
    if(NOT EXISTS ${src})
      file(WRITE ${src} "// The translation unit that builds the shared precompiled header.\n")
    endif()
    add_library(${pch} OBJECT EXCLUDE_FROM_ALL ${src})
    target_link_libraries(${pch} PRIVATE opencv_core opencv_imgproc)
    if(pch STREQUAL "headloc_pch_test")
      target_link_libraries(${pch} PRIVATE GTest::gtest)
      target_precompile_headers(${pch} PRIVATE ${HEADLOC_PCH_HEADERS} <gtest/gtest.h>)
    else()
      set_target_properties(${pch} PROPERTIES POSITION_INDEPENDENT_CODE ON)
      target_precompile_headers(${pch} PRIVATE ${HEADLOC_PCH_HEADERS})
    endif()
    headloc_common_flags(${pch})
  endif()
  target_precompile_headers(${target} REUSE_FROM ${pch})
endfunction()
