# Tests of lancio::socketcan.
#  - socketcan_error_frame_test: pure functions (error-frame decoding), a plain unit test (label socketcan).
#  - socketcan_test: SocketCanBus on a real vcan interface; one ctest test run inside hil/with-vcan (label hil).
#  - socketcan_bench: throughput and round-trip figures (Google Benchmark; run it through hil/with-vcan).

add_executable(socketcan_error_frame_test error_frame_test.cpp)
target_link_libraries(socketcan_error_frame_test PRIVATE lancio::socketcan GTest::gtest_main)
gtest_discover_tests(socketcan_error_frame_test TEST_PREFIX "socketcan." PROPERTIES LABELS socketcan)

add_executable(socketcan_test socketcan_test.cpp)
target_link_libraries(socketcan_test PRIVATE lancio::socketcan GTest::gtest_main)
# All cases in one guest (a user-mode Linux boot costs seconds); --gtest_output keeps per-case results.
# Not in a cross build: the binary is built (it must compile for the target) but needs a vcan bus to run.
if(NOT CMAKE_CROSSCOMPILING)
  lancio_add_hil_test(NAME socketcan.hil COMMAND socketcan_test
    --gtest_output=xml:${CMAKE_CURRENT_BINARY_DIR}/socketcan_test.xml TIMEOUT 120 LABELS socketcan)
endif()

if(LANCIO_BUILD_BENCHMARKS)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    add_executable(socketcan_bench bus_bench.cpp)
    target_link_libraries(socketcan_bench PRIVATE lancio::socketcan benchmark::benchmark Threads::Threads)
  else()
    message(STATUS "tests/socketcan: Google Benchmark not found, socketcan_bench not built")
  endif()
endif()
