# headloc::cli: the header-only command-line helper of every program, bench and tool (cli.h).
# Include it as "common/cli.h".
add_library(headloc_cli INTERFACE)
add_library(headloc::cli ALIAS headloc_cli)
target_include_directories(headloc_cli INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(headloc_cli INTERFACE headloc::core Boost::program_options)
