find_package(nlohmann_json 3 REQUIRED)  # oak-import reads DepthAI calib.json
headloc_add_app(headloc
  SOURCES main.cc rectify_command.cc disparity_command.cc eval_disparity_command.cc skin_command.cc locate_command.cc oak_command.cc
  DEPS headloc::core headloc::stereo headloc::skin headloc::head headloc::pose headloc::io headloc::cli
       nlohmann_json::nlohmann_json opencv_videoio)
target_include_directories(headloc PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
