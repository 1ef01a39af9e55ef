# Unit tests of the command message format (common/command.hpp) and of lancio::rt_server against a fake loop.
add_executable(server_test command_test.cpp server_test.cpp)
target_link_libraries(server_test PRIVATE lancio::rt_server GTest::gtest_main)
# The tests sign and verify with the server's own HMAC helpers (libsodium).
gtest_discover_tests(server_test TEST_PREFIX "server." PROPERTIES LABELS server)
