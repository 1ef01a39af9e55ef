# lancio::common — the CAN protocol, units, errors, candump lines, plan and model formats, inference kernels.
add_library(lancio_common src/protocol.cpp src/candump_log.cpp src/crc32.cpp src/plan.cpp src/model.cpp src/command.cpp)
add_library(lancio::common ALIAS lancio_common)
target_include_directories(lancio_common PUBLIC include)
target_link_libraries(lancio_common PUBLIC Eigen3::Eigen)
# The DBC describing every frame of common/include/lancio/common/protocol.hpp (checked by tests/common).
set(LANCIO_DBC_FILE ${CMAKE_CURRENT_SOURCE_DIR}/lancio.dbc CACHE INTERNAL "lancio DBC file")

add_subdirectory(config)  # lancio::config: lancio-rt's TOML file, loaded and validated (needs toml++)
add_subdirectory(socketcan)  # lancio::socketcan: the SocketCAN driver of lancio-rt, lancio-sim and the host's recorder
# lancio::launch: lancio-sim and lancio-rt as child processes (lancio stack, the experiments, the HIL client). Built
# with its users, the host and the HIL tools; a firmware-only build (the cross build) has none, and lancio-rt never
# links it.
if(LANCIO_BUILD_HOST OR LANCIO_BUILD_HIL)
  add_subdirectory(launch)
endif()
