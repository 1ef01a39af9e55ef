# Unit tests of the host CLI: plan import (CSV), inspect (JSON), and `lancio` commands in-process against a real
# command server (lancio::rt_server) with a fake loop.
add_executable(host_test planio_test.cpp cli_test.cpp commands_test.cpp)
target_include_directories(host_test PRIVATE ${PROJECT_SOURCE_DIR}/tests/server)  # test_support.hpp
target_link_libraries(host_test PRIVATE lancio::host_cli lancio::host_planio lancio::host_client lancio::rt_server
  GTest::gtest_main)
gtest_discover_tests(host_test TEST_PREFIX "host." PROPERTIES LABELS host)
