# lancio::rt_server — the command server thread of lancio-rt (firmware/README.md "server/"): UNIX socket (0660)
# by default, TCP only with a key (HMAC-SHA256 per message, libsodium), strictly increasing sequences. Hands
# requests to the loop through rt::Mailbox / rt::PlanStore (firmware/core, header-only). Not real-time itself.

# libsodium for the HMAC. Without it (e.g. a cross build with only the C/C++ runtime) the server is built
# UNIX-socket only and refuses a key / TCP at start with a clear message.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(LANCIO_SODIUM QUIET IMPORTED_TARGET libsodium)
endif()

add_library(lancio_rt_server src/command_server.cpp src/auth.cpp)
add_library(lancio::rt_server ALIAS lancio_rt_server)
target_include_directories(lancio_rt_server PUBLIC include
  # rt::Mailbox / PlanStore / TelemetryRecord are header-only types of firmware/core and firmware/telemetry.
  ${PROJECT_SOURCE_DIR}/firmware/core/include ${PROJECT_SOURCE_DIR}/firmware/telemetry/include)
# Only their headers are used, so the server does not link lancio::rt_core / lancio::rt_telemetry.
target_link_libraries(lancio_rt_server PUBLIC lancio::common Threads::Threads)
target_compile_features(lancio_rt_server PUBLIC cxx_std_20)
if(LANCIO_SODIUM_FOUND)
  target_link_libraries(lancio_rt_server PRIVATE PkgConfig::LANCIO_SODIUM)
  target_compile_definitions(lancio_rt_server PRIVATE LANCIO_HAVE_SODIUM=1)
else()
  message(STATUS "lancio_rt_server: libsodium not found: TCP and keys disabled (UNIX socket only)")
endif()
