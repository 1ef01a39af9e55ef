# Unit tests of lancio::throwing (host/throwing).
find_package(nlohmann_json 3 REQUIRED)
add_executable(throwing_test throwing_test.cpp)
target_link_libraries(throwing_test PRIVATE lancio::throwing nlohmann_json::nlohmann_json GTest::gtest_main)
gtest_discover_tests(throwing_test TEST_PREFIX "throwing." PROPERTIES LABELS "unit;host" DISCOVERY_TIMEOUT 60)
