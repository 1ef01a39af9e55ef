# lancio-hil-demo: lancio-sim in lockstep on vcan0, a scripted arm motion over CAN, the palm path.
# Run: hil/with-vcan build/default/hil/demo/lancio-hil-demo
find_package(CLI11 REQUIRED CONFIG)
find_package(fmt REQUIRED)
add_executable(lancio-hil-demo main.cpp)
target_link_libraries(lancio-hil-demo PRIVATE lancio::hil_client lancio::socketcan fmt::fmt CLI11::CLI11)
# Build the simulator with the demo (the demo finds it through the path lancio_hil_client baked in).
add_dependencies(lancio-hil-demo lancio-sim)
