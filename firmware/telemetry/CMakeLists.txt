# lancio::rt_telemetry — SPSC rings from the loop, telemetry writer (binary + CSV + one stream subscriber),
# the --log-can candump writer. Producer side real-time safe.
add_library(lancio_rt_telemetry src/telemetry.cpp src/can_log.cpp)
add_library(lancio::rt_telemetry ALIAS lancio_rt_telemetry)
target_include_directories(lancio_rt_telemetry PUBLIC include)
target_link_libraries(lancio_rt_telemetry PUBLIC lancio::common Threads::Threads)

add_executable(lancio-rt-telemetry src/telemetry_tool.cpp)
target_link_libraries(lancio-rt-telemetry PRIVATE lancio::rt_telemetry)
