# A project outside headloc, built against an installed headloc (tests/package/consumer_test.sh).
cmake_minimum_required(VERSION 3.20)
project(headloc_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(headloc 0.1 REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE headloc::monitor headloc::core)
