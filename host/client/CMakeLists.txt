# lancio::host_client — connects to lancio-rt (UNIX socket, or TCP with a key), signs requests, reads answers
# and the telemetry stream. Host only.
add_library(lancio_host_client STATIC src/client.cpp)
add_library(lancio::host_client ALIAS lancio_host_client)
target_include_directories(lancio_host_client PUBLIC include)
target_link_libraries(lancio_host_client PUBLIC lancio::common PRIVATE PkgConfig::LANCIO_HOST_SODIUM)
target_compile_features(lancio_host_client PUBLIC cxx_std_20)
