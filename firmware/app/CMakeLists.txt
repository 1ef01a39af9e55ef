# lancio-rt — main: flags + TOML config (read and validated by lancio::config), lifecycle, the loop, threads.
# Header-only CLI11 (and toml++ through lancio::config) only.
find_path(LANCIO_CLI11_INCLUDE CLI/CLI.hpp)
if(NOT LANCIO_CLI11_INCLUDE)
  # lancio-rt is the product: a missing header library is an install step to fix (make deps), never a silent skip.
  message(FATAL_ERROR "lancio-rt needs CLI11 (libcli11-dev): run `make deps`")
endif()

# lancio::rt_app — the loop (lancio/rt/loop.hpp: rt::Loop, the realtime and lockstep pacers, the development
# flags' run), the loop's log ring and the periodic timer (also used by tests/bench); the zero-allocation test
# runs this loop.
add_library(lancio_rt_app src/loop.cpp)
add_library(lancio::rt_app ALIAS lancio_rt_app)
target_include_directories(lancio_rt_app PUBLIC include)
target_link_libraries(lancio_rt_app PUBLIC lancio::rt_core lancio::rt_telemetry)

add_executable(lancio-rt src/main.cpp)
target_include_directories(lancio-rt SYSTEM PRIVATE ${LANCIO_CLI11_INCLUDE})
# The command server is always built (without libsodium it is UNIX-socket only: firmware/server says so at
# configure time), so lancio-rt always has it.
target_link_libraries(lancio-rt PRIVATE lancio::config lancio::rt_app lancio::rt_core lancio::rt_server lancio::rt_telemetry
  lancio::socketcan Threads::Threads)

# ---- Installation: `cmake --install BUILD [--prefix STAGE]` (README.md "Running on a robot") ----------------------
#   bin/lancio-rt, bin/lancio-rt-telemetry
#   lib/systemd/system/lancio-rt.service   the unit (real-time limits, capabilities, user lancio, /run/lancio)
#   lib/sysusers.d/lancio.conf             the user and group lancio (systemd-sysusers)
#   etc/lancio/lancio-rt.toml              the example config for a robot (bus can = LANCIO_RT_CAN), the template of
#                                          the robot's own LANCIO_RT_CONFIG_FILE (/etc/lancio/lancio-rt.toml), which
#                                          the unit reads; copied there once by hand, so a reinstall never replaces it
# Paths inside the unit are the configure-time ones (CMAKE_INSTALL_PREFIX, default /usr/local): stage with
# --prefix or DESTDIR, then copy the tree to that prefix on the robot.
#
# Components (the .deb package lancio-rt, packaging/CMakeLists.txt, is made of rt and rt-package):
#   rt          the binaries and the sysusers file: in `cmake --install` and in the package
#   rt-local    `cmake --install` only: the unit for CMAKE_INSTALL_PREFIX, the config template under the prefix
#   rt-package  the package only (EXCLUDE_FROM_ALL): the unit for LANCIO_PACKAGE_PREFIX (/usr) and the config
#               itself at LANCIO_RT_CONFIG_FILE, a conffile that dpkg never replaces once edited
include(GNUInstallDirs)
set(LANCIO_RT_CAN can0 CACHE STRING "CAN interface of the installed service and config")
set(LANCIO_RT_CONFIG_FILE /etc/lancio/lancio-rt.toml CACHE FILEPATH "Config file the installed service reads")
target_compile_definitions(lancio-rt PRIVATE LANCIO_VERSION="${LANCIO_VERSION}")

install(TARGETS lancio-rt lancio-rt-telemetry RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT rt)
install(FILES lancio.sysusers.conf DESTINATION lib/sysusers.d RENAME lancio.conf COMPONENT rt)

set(LANCIO_RT_BINDIR ${CMAKE_INSTALL_FULL_BINDIR})
configure_file(lancio-rt.service.in lancio-rt.service @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt.service DESTINATION lib/systemd/system COMPONENT rt-local)
set(LANCIO_RT_BINDIR ${LANCIO_PACKAGE_PREFIX}/${CMAKE_INSTALL_BINDIR})
configure_file(lancio-rt.service.in package/lancio-rt.service @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/package/lancio-rt.service DESTINATION lib/systemd/system
        COMPONENT rt-package EXCLUDE_FROM_ALL)

# The robot's config: the example with the bus set to LANCIO_RT_CAN (checked below and by `--check-config` tests).
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS lancio-rt.example.toml)
file(READ lancio-rt.example.toml _lancio_rt_toml)
set(_lancio_rt_can_line "can = \"vcan0\"")
string(FIND "${_lancio_rt_toml}" "${_lancio_rt_can_line}" _at)
if(_at EQUAL -1)
  message(FATAL_ERROR "firmware/app: lancio-rt.example.toml has no line '${_lancio_rt_can_line}' to set the bus of the installed config")
endif()
string(REPLACE "${_lancio_rt_can_line}" "can = \"${LANCIO_RT_CAN}\"" _lancio_rt_toml "${_lancio_rt_toml}")
string(REPLACE "# lancio-rt example configuration" "# lancio-rt configuration for a robot (firmware/app/lancio-rt.example.toml with bus.can = ${LANCIO_RT_CAN})"
       _lancio_rt_toml "${_lancio_rt_toml}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt.toml "${_lancio_rt_toml}")
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt.toml DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/lancio
        COMPONENT rt-local)
cmake_path(GET LANCIO_RT_CONFIG_FILE PARENT_PATH _lancio_rt_config_dir)
cmake_path(GET LANCIO_RT_CONFIG_FILE FILENAME _lancio_rt_config_name)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt.toml DESTINATION ${_lancio_rt_config_dir}
        RENAME ${_lancio_rt_config_name} COMPONENT rt-package EXCLUDE_FROM_ALL)

# Both configs must load and validate (runs under the emulator in a cross build).
if(LANCIO_BUILD_TESTS)
  add_test(NAME lancio_rt.example_config_is_valid
           COMMAND lancio-rt --config ${CMAKE_CURRENT_SOURCE_DIR}/lancio-rt.example.toml --check-config)
  add_test(NAME lancio_rt.installed_config_is_valid
           COMMAND lancio-rt --config ${CMAKE_CURRENT_BINARY_DIR}/lancio-rt.toml --check-config)
  # --version prints LANCIO_VERSION, the version the packages carry.
  add_test(NAME lancio_rt.version COMMAND lancio-rt --version)
  string(REPLACE "." "\\." _lancio_version_re "${LANCIO_VERSION}")
  string(REPLACE "+" "\\+" _lancio_version_re "${_lancio_version_re}")
  set_tests_properties(lancio_rt.version PROPERTIES PASS_REGULAR_EXPRESSION "^lancio-rt ${_lancio_version_re}\n$")
  set_tests_properties(lancio_rt.example_config_is_valid lancio_rt.installed_config_is_valid lancio_rt.version
                       PROPERTIES LABELS packaging)
endif()
