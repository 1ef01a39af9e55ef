# lancio-sim: the HIL simulator. lancio_sim_core (world + boards + routing + faults + profile, testable against any
# lancio::can::Bus) and the lancio-sim executable (flags + SocketCAN). See README.md.
add_library(lancio_sim_core STATIC src/sim_core.cpp)
add_library(lancio::sim_core ALIAS lancio_sim_core)
target_include_directories(lancio_sim_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(lancio_sim_core PUBLIC lancio::common lancio::sim_boards lancio::sim_arm Eigen3::Eigen)
target_compile_features(lancio_sim_core PUBLIC cxx_std_20)

find_package(CLI11 REQUIRED CONFIG)
add_executable(lancio-sim src/main.cpp)
target_link_libraries(lancio-sim PRIVATE lancio::sim_core lancio::config lancio::socketcan CLI11::CLI11)
install(TARGETS lancio-sim RUNTIME DESTINATION bin COMPONENT host)  # the .deb package lancio (packaging/)
