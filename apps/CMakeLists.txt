# Each program has its own folder; `headloc` is the multi-command program for offline work.
file(GLOB app_dirs LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${app_dirs})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt AND NOT dir IN_LIST HEADLOC_SKIP)
    add_subdirectory(${dir})
  endif()
endforeach()
