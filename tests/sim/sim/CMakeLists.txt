add_executable(sim_core_test sim_core_test.cpp)
target_link_libraries(sim_core_test PRIVATE lancio::sim_core GTest::gtest_main)
gtest_discover_tests(sim_core_test DISCOVERY_TIMEOUT 60)

# lancio-sim --config goes through lancio-rt's validation: a bad file is refused naming the key, before any bus.
if(TARGET lancio-sim)
  add_test(NAME sim_config_refused
           COMMAND lancio-sim --config ${CMAKE_CURRENT_SOURCE_DIR}/setup_outside_soft_limits.toml --can nonexistent0)
  set_tests_properties(sim_config_refused PROPERTIES
    PASS_REGULAR_EXPRESSION "lancio-sim: config .*setup_outside_soft_limits.toml: arm.setup_deg\\[3\\]: 105 deg is outside")
endif()
