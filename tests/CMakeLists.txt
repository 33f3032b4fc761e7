# One folder of GoogleTest suites per library module (tests/stereo/..., mirroring lib/).
file(GLOB app_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${app_dirs})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt AND NOT dir IN_LIST HEADLOC_SKIP)
    add_subdirectory(${dir})
  endif()
endforeach()

# The package tests (label "package"; they need the whole Release tree built, so the sanitizer
# passes leave them out): cmake --install into a temporary prefix and a consumer project built
# against it with find_package(headloc) and with pkg-config; the runnable blocks of README.md and
# docs/*.md. The Debian package test needs root: scripts/test.sh runs tests/package/deb_test.sh.
if(HEADLOC_INSTALL)
  add_test(NAME package.install_consumer
           COMMAND ${PROJECT_SOURCE_DIR}/tests/package/consumer_test.sh ${PROJECT_BINARY_DIR}
                   ${PROJECT_VERSION})
  set_tests_properties(package.install_consumer PROPERTIES LABELS "package;no_asan" TIMEOUT 600)
endif()
add_test(NAME package.docs COMMAND ${PROJECT_SOURCE_DIR}/tests/package/docs_test.sh ${PROJECT_BINARY_DIR}
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(package.docs PROPERTIES LABELS "package;no_asan" TIMEOUT 900)
