# Dependency layers, lowest first: core <- calib, stereo, skin <- head <- pose, track <- monitor;
# io <- core. pose needs only core (it reads a disparity map and a head centre).
add_subdirectory(core)
foreach(module calib stereo skin head pose track monitor io testing)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt AND NOT module IN_LIST HEADLOC_SKIP)
    add_subdirectory(${module})
  endif()
endforeach()
