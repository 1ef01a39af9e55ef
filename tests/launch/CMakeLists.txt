# Tests of lancio::launch (child processes, finding programs, command lines, readiness waits); /bin/sh stands in for
# lancio-sim and lancio-rt, no CAN needed.
add_executable(launch_test launch_test.cpp)
target_link_libraries(launch_test PRIVATE lancio::launch GTest::gtest_main)
gtest_discover_tests(launch_test TEST_PREFIX "launch." PROPERTIES LABELS launch)
