# packaging/ — the .deb packages, made by CPack's DEB generator from the project's install rules (`make package`,
# packaging/README.md):
#   lancio-rt  components rt + rt-package (firmware/app): the controller for the robot. From the default build it is
#              the build machine's architecture (amd64), from the aarch64 cross build arm64.
#   lancio     components host + host-package: the workstation tools (lancio, lancio-sim, the docs); only where
#              the host CLI is built.
# Depends are computed by dpkg-shlibdeps from the binaries (plus the sysusers provider lancio-rt's postinst runs).
# The version is LANCIO_VERSION (project(VERSION), or LANCIO_VERSION_OVERRIDE).
include(GNUInstallDirs)

find_program(LANCIO_DPKG_ARCHITECTURE dpkg-architecture)
if(NOT LANCIO_DPKG_ARCHITECTURE)
  message(STATUS "packaging: no dpkg-architecture (Debian package dpkg-dev; make deps-package): no .deb packages")
  return()
endif()

# The packages' Debian architecture: the target's, from its GNU triplet (aarch64-linux-gnu -> arm64).
if(CMAKE_CROSSCOMPILING)
  if(NOT CMAKE_LIBRARY_ARCHITECTURE)
    message(FATAL_ERROR "packaging: cross build without CMAKE_LIBRARY_ARCHITECTURE: cannot tell the Debian architecture")
  endif()
  execute_process(COMMAND ${LANCIO_DPKG_ARCHITECTURE} -t ${CMAKE_LIBRARY_ARCHITECTURE} -qDEB_HOST_ARCH
                  OUTPUT_VARIABLE LANCIO_DEB_ARCH OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
else()
  execute_process(COMMAND ${LANCIO_DPKG_ARCHITECTURE} -qDEB_HOST_ARCH
                  OUTPUT_VARIABLE LANCIO_DEB_ARCH OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
endif()
if(NOT LANCIO_DEB_ARCH)
  message(FATAL_ERROR "packaging: dpkg-architecture gave no Debian architecture for ${CMAKE_SYSTEM_PROCESSOR}")
endif()
set(LANCIO_DEB_ARCH ${LANCIO_DEB_ARCH} PARENT_SCOPE)  # tests/packaging

set(LANCIO_PACKAGE_MAINTAINER "lancio maintainers <maintainers@lancio.invalid>" CACHE STRING
    "Maintainer field of the .deb packages")

# ---- Files only the packages carry: copyright and changelog (Debian policy 12.5, 12.7), the docs -----------------
# A native package's changelog: one entry for this version, dated from SOURCE_DATE_EPOCH when set (reproducible).
string(TIMESTAMP _lancio_changelog_date "%a, %d %b %Y %H:%M:%S +0000" UTC)
foreach(_pkg lancio-rt lancio)
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/${_pkg}/changelog
       "${_pkg} (${LANCIO_VERSION}) unstable; urgency=medium\n\n"
       "  * lancio ${LANCIO_VERSION}; the changes are in the project's git history.\n\n"
       " -- ${LANCIO_PACKAGE_MAINTAINER}  ${_lancio_changelog_date}\n")
  execute_process(COMMAND gzip -9nf ${CMAKE_CURRENT_BINARY_DIR}/${_pkg}/changelog RESULT_VARIABLE _rc)
  if(NOT _rc EQUAL 0)
    message(FATAL_ERROR "packaging: gzip of ${_pkg}/changelog failed")
  endif()
endforeach()

set(_lancio_rt_doc ${LANCIO_PACKAGE_PREFIX}/${CMAKE_INSTALL_DATAROOTDIR}/doc/lancio-rt)
install(FILES copyright ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt/changelog.gz DESTINATION ${_lancio_rt_doc}
        COMPONENT rt-package EXCLUDE_FROM_ALL)
install(FILES ${PROJECT_SOURCE_DIR}/firmware/README.md DESTINATION ${_lancio_rt_doc}
        COMPONENT rt-package EXCLUDE_FROM_ALL)

# conffiles: the config lancio-rt.service reads (dpkg keeps an edited one on every upgrade).
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt/conffiles "${LANCIO_RT_CONFIG_FILE}\n")

set(CPACK_COMPONENTS_ALL rt rt-package)
set(CPACK_COMPONENT_RT_GROUP rt)
set(CPACK_COMPONENT_RT-PACKAGE_GROUP rt)
set(CPACK_DEBIAN_RT_PACKAGE_NAME lancio-rt)
set(CPACK_DEBIAN_RT_DESCRIPTION "real-time controller of the lancio arm (SocketCAN bus master)
lancio-rt runs on the robot's computer as the systemd service lancio-rt, the
only master of the arm's CAN bus: it discovers and configures the motor
boards, holds the setup posture, executes uploaded plans tick by tick,
supervises (joint, command and Cartesian limits, board silence, bus errors)
and records telemetry.
The package installs the controller, lancio-rt-telemetry, the unit, the
system user lancio and the configuration /etc/lancio/lancio-rt.toml. The
service is neither enabled nor started: every start moves the arm to the
setup posture.")
set(CPACK_DEBIAN_RT_PACKAGE_SECTION misc)
# postinst runs systemd-sysusers (the same alternatives debhelper's dh_installsysusers names).
set(CPACK_DEBIAN_RT_PACKAGE_DEPENDS "systemd | systemd-standalone-sysusers | systemd-sysusers")
set(CPACK_DEBIAN_RT_PACKAGE_CONTROL_EXTRA
    ${CMAKE_CURRENT_SOURCE_DIR}/lancio-rt/postinst ${CMAKE_CURRENT_SOURCE_DIR}/lancio-rt/prerm
    ${CMAKE_CURRENT_SOURCE_DIR}/lancio-rt/postrm ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt/conffiles)

if(TARGET lancio)
  set(_lancio_doc ${LANCIO_PACKAGE_PREFIX}/${CMAKE_INSTALL_DATAROOTDIR}/doc/lancio)
  install(FILES copyright ${CMAKE_CURRENT_BINARY_DIR}/lancio/changelog.gz ${PROJECT_SOURCE_DIR}/README.md
          DESTINATION ${_lancio_doc} COMPONENT host-package EXCLUDE_FROM_ALL)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/docs/ DESTINATION ${_lancio_doc}/docs COMPONENT host-package
          EXCLUDE_FROM_ALL FILES_MATCHING PATTERN "*.md")
  install(FILES ${PROJECT_SOURCE_DIR}/hil/sim/README.md DESTINATION ${_lancio_doc}/lancio-sim
          COMPONENT host-package EXCLUDE_FROM_ALL)
  # The planner, babbling and lancio-sim read lancio-rt's config (--config): the example to start from.
  install(FILES ${PROJECT_SOURCE_DIR}/firmware/app/lancio-rt.example.toml DESTINATION ${_lancio_doc}/examples
          COMPONENT host-package EXCLUDE_FROM_ALL)

  list(APPEND CPACK_COMPONENTS_ALL host host-package)
  set(CPACK_COMPONENT_HOST_GROUP host)
  set(CPACK_COMPONENT_HOST-PACKAGE_GROUP host)
  set(CPACK_DEBIAN_HOST_PACKAGE_NAME lancio)
  set(CPACK_DEBIAN_HOST_DESCRIPTION "workstation tools of the lancio arm controller (CLI, HIL simulator)
lancio is the workstation CLI of the lancio learned Cartesian controller:
motor babbling, datasets, NARX and LSTM training, model selection, reach and
throw planning through the learned model, experiments, and the commands to
lancio-rt (upload, start, abort, status, run). lancio-sim emulates the arm's
motor boards and palm tracker on a CAN interface with an ODE model of the
arm, hand and ball.")
  set(CPACK_DEBIAN_HOST_PACKAGE_SECTION science)
endif()

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME lancio)
set(CPACK_PACKAGE_VERSION ${LANCIO_VERSION})
set(CPACK_PACKAGE_CONTACT ${LANCIO_PACKAGE_MAINTAINER})
set(CPACK_PACKAGING_INSTALL_PREFIX ${LANCIO_PACKAGE_PREFIX})
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_GROUPING ONE_PER_GROUP)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # <package>_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE ${LANCIO_DEB_ARCH})
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)  # maintainer scripts 0755, conffiles 0644
set(CPACK_DEBIAN_COMPRESSION_TYPE xz)
set(CPACK_STRIP_FILES ON)  # with the build's strip (aarch64-linux-gnu-strip in the cross build)

# dpkg-shlibdeps computes a cross package's Depends from the target's libraries (Debian multiarch: libc6:arm64 ...
# in /usr/lib/aarch64-linux-gnu, whose symbols files name the packages) when told the host architecture.
# cpack reads this file before it runs the DEB generator.
configure_file(cpack-project-config.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/cpack-project-config.cmake @ONLY)
set(CPACK_PROJECT_CONFIG_FILE ${CMAKE_CURRENT_BINARY_DIR}/cpack-project-config.cmake)

include(CPack)
