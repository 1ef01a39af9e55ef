# Firmware modules: everything lancio-rt runs. Cross-compiles with only Eigen headers and the C/C++ runtime.
add_subdirectory(socketcan)
