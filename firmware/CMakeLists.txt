# Firmware modules: everything lancio-rt runs. Cross-compiles with only Eigen headers and the C/C++ runtime.
# The SocketCAN driver lancio-rt uses is common/socketcan (lancio::socketcan), shared with host/ and hil/.
add_subdirectory(telemetry)  # lancio::rt_telemetry: the telemetry ring, binary log and CSV export
add_subdirectory(core)       # lancio::rt_core: the tick
add_subdirectory(server)     # lancio::rt_server: the command server thread (UNIX socket / TCP + HMAC)
add_subdirectory(app)        # lancio-rt
