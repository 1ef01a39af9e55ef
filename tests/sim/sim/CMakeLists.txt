add_executable(sim_core_test sim_core_test.cpp)
target_link_libraries(sim_core_test PRIVATE lancio::sim_core GTest::gtest_main)
gtest_discover_tests(sim_core_test DISCOVERY_TIMEOUT 60)
