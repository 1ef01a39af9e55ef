# Unit tests of the planner (host/planner): the forward models against the firmware kernel, BPTT and
# objective gradients against finite differences, the cost pieces, plan_reach / plan_throw on small in-memory
# models, refusals, plan files, lancio-rt configuration.
add_executable(planner_test model_test.cpp costs_test.cpp plan_test.cpp throw_primitive_test.cpp)
target_link_libraries(planner_test PRIVATE lancio::planner lancio::narx lancio::host_lstm lancio::common
  lancio::sim_arm GTest::gtest_main)
target_compile_definitions(planner_test PRIVATE
  LANCIO_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/firmware/app/lancio-rt.example.toml")
gtest_discover_tests(planner_test TEST_PREFIX "planner." PROPERTIES LABELS "unit;host" DISCOVERY_TIMEOUT 60)

# lancio-rt --check-config and the planner's --config refuse and accept the same files, naming the same key.
if(TARGET lancio-rt)
  add_executable(config_parity_test config_parity_test.cpp)
  target_link_libraries(config_parity_test PRIVATE lancio::planner GTest::gtest_main)
  target_compile_definitions(config_parity_test PRIVATE LANCIO_RT_BINARY="$<TARGET_FILE:lancio-rt>"
    LANCIO_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/firmware/app/lancio-rt.example.toml")
  add_dependencies(config_parity_test lancio-rt)
  gtest_discover_tests(config_parity_test TEST_PREFIX "planner." PROPERTIES LABELS "unit;host")
endif()
