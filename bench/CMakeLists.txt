# Google Benchmark programs, one folder per module; each runs its OpenCV peer in the same run.
file(GLOB app_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${app_dirs})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt AND NOT dir IN_LIST HEADLOC_SKIP)
    add_subdirectory(${dir})
  endif()
endforeach()
