# Install rules (GNUInstallDirs), the CMake package (find_package(headloc) with the imported
# targets headloc::core, headloc::stereo, ...), the pkg-config file headloc.pc and the Debian
# package (CPack: `cpack -G DEB` in the build folder, or the target `package`).
#
#   <prefix>/bin/                          headloc, headloc-monitor, headloc-calibrate, headloc-train-skin
#   <prefix>/<libdir>/libheadloc_*.a       the libraries (static, position independent)
#   <prefix>/include/headloc/<module>/     their public headers
#   <prefix>/<libdir>/cmake/headloc/       headlocConfig.cmake, headlocConfigVersion.cmake, targets
#   <prefix>/<libdir>/pkgconfig/headloc.pc
#   <prefix>/share/headloc/models/         the models (models/*.yml, *.yml.gz)
#   <prefix>/share/headloc/examples/       the example cell config and camera environment file
#   <prefix>/share/headloc/setup/          the setup page of headloc-monitor --setup (web/setup/)
#   <prefix>/lib/systemd/system/           headloc-monitor@.service (ExecStart in <prefix>/bin)
#   <prefix>/share/doc/headloc/            README.md and docs/
#
# The libraries' header-level dependencies (OpenCV, Eigen) are public; the others (Ceres,
# yaml-cpp, libmosquitto, libjpeg) are needed only when linking, because the libraries
# are static: headlocConfig.cmake finds them all, headloc.pc lists them.
include(CMakePackageConfigHelpers)

set(HEADLOC_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/headloc)
set(HEADLOC_UNIT_DIR lib/systemd/system CACHE STRING
    "Where the systemd unit goes, relative to the prefix (or absolute)")

# Programs (a folder left out with HEADLOC_SKIP has no target).
foreach(program headloc headloc-monitor headloc-calibrate headloc-train-skin)
  if(TARGET ${program})
    install(TARGETS ${program} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT runtime)
  endif()
endforeach()

file(GLOB headloc_models ${PROJECT_SOURCE_DIR}/models/*.yml ${PROJECT_SOURCE_DIR}/models/*.yml.gz)
install(FILES ${headloc_models} DESTINATION ${CMAKE_INSTALL_DATADIR}/headloc/models
        COMPONENT runtime)
install(FILES ${PROJECT_SOURCE_DIR}/deploy/cell.example.yml
              ${PROJECT_SOURCE_DIR}/deploy/cell1.env.example
        DESTINATION ${CMAKE_INSTALL_DATADIR}/headloc/examples COMPONENT runtime)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/web/setup/ DESTINATION ${CMAKE_INSTALL_DATADIR}/headloc/setup
        COMPONENT runtime)
file(GLOB headloc_docs ${PROJECT_SOURCE_DIR}/docs/*.md ${PROJECT_SOURCE_DIR}/docs/*.png)
install(FILES ${PROJECT_SOURCE_DIR}/README.md ${headloc_docs}
        DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT runtime)
file(GLOB headloc_doc_images ${PROJECT_SOURCE_DIR}/docs/images/*.png)
install(FILES ${headloc_doc_images} DESTINATION ${CMAKE_INSTALL_DOCDIR}/images COMPONENT runtime)

# The unit names its program by absolute path: point it at the installed one. Done at install
# time because the prefix is only known then (cmake --install --prefix, CPack's /usr).
install(CODE "
  file(READ \"${PROJECT_SOURCE_DIR}/deploy/headloc-monitor.service\" unit)
  set(bindir \"${CMAKE_INSTALL_BINDIR}\")
  if(NOT IS_ABSOLUTE \"\${bindir}\")
    set(bindir \"\${CMAKE_INSTALL_PREFIX}/\${bindir}\")
  endif()
  string(REPLACE \"/usr/local/bin/headloc-monitor\" \"\${bindir}/headloc-monitor\" unit \"\${unit}\")
  set(unitdir \"${HEADLOC_UNIT_DIR}\")
  if(NOT IS_ABSOLUTE \"\${unitdir}\")
    set(unitdir \"\${CMAKE_INSTALL_PREFIX}/\${unitdir}\")
  endif()
  set(dest \"\$ENV{DESTDIR}\${unitdir}/headloc-monitor@.service\")
  message(STATUS \"Installing: \${dest}\")
  file(WRITE \"\${dest}\" \"\${unit}\")
  list(APPEND CMAKE_INSTALL_MANIFEST_FILES \"\${dest}\")
" COMPONENT runtime)

# The CMake package.
install(EXPORT headlocTargets NAMESPACE headloc:: FILE headlocTargets.cmake
        DESTINATION ${HEADLOC_CMAKE_DIR} COMPONENT dev)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/headlocConfig.cmake.in
  ${PROJECT_BINARY_DIR}/headlocConfig.cmake INSTALL_DESTINATION ${HEADLOC_CMAKE_DIR})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/headlocConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/headlocConfig.cmake
              ${PROJECT_BINARY_DIR}/headlocConfigVersion.cmake
        DESTINATION ${HEADLOC_CMAKE_DIR} COMPONENT dev)

# headloc.pc: relocatable (prefix from the file's own place), so `cmake --install --prefix DIR`
# gives a working file without reconfiguring. Static libraries, dependants first.
set(pc_libs "")
foreach(module pose_data sequence_eval monitor track io pose head skin stereo calib testing core)
  if(TARGET headloc_${module})
    string(APPEND pc_libs " -lheadloc_${module}")
  endif()
endforeach()
if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}")
  set(pc_prefix "${CMAKE_INSTALL_PREFIX}")
  set(pc_libdir "${CMAKE_INSTALL_LIBDIR}")
else()
  file(RELATIVE_PATH pc_up "/root/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/root")
  set(pc_prefix "\${pcfiledir}/${pc_up}")
  set(pc_libdir "\${prefix}/${CMAKE_INSTALL_LIBDIR}")
endif()
configure_file(${PROJECT_SOURCE_DIR}/cmake/headloc.pc.in ${PROJECT_BINARY_DIR}/headloc.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/headloc.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig
        COMPONENT dev)

# The Debian package: headloc_<version>_amd64.deb, everything above under /usr. Depends: the
# shared libraries the programs load, found by dpkg-shlibdeps (dpkg-dev). Building against the
# installed libraries needs the -dev packages too: Suggests lists them. The postinst makes the
# service user `headloc` and /var/log/headloc, /var/lib/headloc (the unit writes there).
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME headloc)
set(CPACK_PACKAGE_VENDOR "headloc")
set(CPACK_PACKAGE_CONTACT "headloc maintainers <headloc@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "${PROJECT_DESCRIPTION}")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "mosquitto")
set(CPACK_DEBIAN_PACKAGE_SUGGESTS
    "libopencv-dev, libopencv-contrib-dev, libeigen3-dev, libceres-dev, libyaml-cpp-dev, libmosquitto-dev, libjpeg-dev, pkg-config")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA ${PROJECT_SOURCE_DIR}/cmake/debian/postinst)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
