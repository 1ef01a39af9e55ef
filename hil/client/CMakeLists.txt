# lancio::hil_client — bus master helper for HIL tests, benchmarks and the demo (host-side, not real-time), and the
# lancio-sim child process they start (lancio::launch, the launcher lancio stack uses too).
add_library(lancio_hil_client STATIC src/client.cpp src/sim_process.cpp)
add_library(lancio::hil_client ALIAS lancio_hil_client)
target_include_directories(lancio_hil_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(lancio_hil_client PUBLIC lancio::common PRIVATE lancio::socketcan lancio::launch)
target_compile_features(lancio_hil_client PUBLIC cxx_std_20)

# Where SimProcess finds lancio-sim by default ($LANCIO_SIM overrides at run time; hil/sim comes first).
target_compile_definitions(lancio_hil_client PRIVATE LANCIO_SIM_PATH="$<TARGET_FILE:lancio-sim>")
