# Tests of firmware/core (rt_core: the controller, the online error compensation), firmware/telemetry (rt_telemetry); fake bus + fake clock, no CAN needed.
if(TARGET lancio_rt_core)
  add_executable(rt_core_test controller_test.cpp compensation_test.cpp)
  target_link_libraries(rt_core_test PRIVATE lancio::rt_core GTest::gtest_main)
  gtest_discover_tests(rt_core_test)

  # Own binary: it replaces malloc / operator new with counting hooks. Runs the controller and lancio-rt's loop.
  add_executable(rt_no_alloc_test no_alloc_test.cpp)
  target_link_libraries(rt_no_alloc_test PRIVATE lancio::rt_app lancio::rt_core GTest::gtest_main)
  gtest_discover_tests(rt_no_alloc_test)
endif()
if(TARGET lancio_rt_telemetry)
  add_executable(rt_telemetry_test telemetry_test.cpp)
  target_link_libraries(rt_telemetry_test PRIVATE lancio::rt_telemetry GTest::gtest_main)
  gtest_discover_tests(rt_telemetry_test)
endif()

add_executable(rt_make_test_plan make_test_plan.cpp)
target_link_libraries(rt_make_test_plan PRIVATE lancio::common)
# End to end against lancio-sim (ctest -L hil), with the HIL cases' process helpers (tests/rt_hil/common.sh). It
# takes the rt_hil cases' arguments (lancio-sim, lancio-rt, lancio, python) but runs neither lancio nor python.
if(TARGET lancio-rt AND TARGET lancio-sim AND COMMAND lancio_add_hil_test)
  lancio_add_hil_test(NAME rt_sim_e2e TIMEOUT 120
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/rt_sim_e2e.sh $<TARGET_FILE:lancio-sim> $<TARGET_FILE:lancio-rt>
            - - $<TARGET_FILE:rt_make_test_plan> $<TARGET_FILE:lancio-rt-telemetry>)
endif()
