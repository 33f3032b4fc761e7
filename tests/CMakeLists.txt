# One folder of GoogleTest suites per library module (tests/stereo/..., mirroring lib/).
file(GLOB app_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${app_dirs})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt AND NOT dir IN_LIST HEADLOC_SKIP)
    add_subdirectory(${dir})
  endif()
endforeach()
