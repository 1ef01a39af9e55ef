add_executable(sim_boards_test boards_test.cpp)
target_link_libraries(sim_boards_test PRIVATE lancio::sim_core GTest::gtest_main)
gtest_discover_tests(sim_boards_test DISCOVERY_TIMEOUT 60)
