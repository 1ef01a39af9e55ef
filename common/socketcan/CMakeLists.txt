# lancio::socketcan — lancio::can::Bus on Linux SocketCAN (CAN_RAW), and the error-frame decoder.
# The only module that calls the socket API. Needs only the C/C++ runtime and Linux UAPI headers.
add_library(lancio_socketcan src/socketcan_bus.cpp src/error_frame.cpp)
add_library(lancio::socketcan ALIAS lancio_socketcan)
target_include_directories(lancio_socketcan PUBLIC include)
target_link_libraries(lancio_socketcan PUBLIC lancio::common)
target_compile_features(lancio_socketcan PUBLIC cxx_std_20)
