# Unit tests of issue 4's learning modules: datasets (round trip, torn records, resume, split, CSV), NARX
# (finite-difference gradients, host vs firmware kernel, LM on a teacher, determinism), evaluation.
add_executable(host_learning_test dataset_test.cpp narx_test.cpp eval_test.cpp)
target_link_libraries(host_learning_test PRIVATE lancio::dataset lancio::narx lancio::eval GTest::gtest_main)
gtest_discover_tests(host_learning_test TEST_PREFIX "host_learning." PROPERTIES LABELS host)

# Test utility: a synthetic babbling dataset from the simulated arm (ArmWorld + boards in velocity mode).
if(TARGET lancio_sim_core)
  find_package(CLI11 REQUIRED)
  add_executable(lancio-sim-babble sim_babble.cpp)
  target_link_libraries(lancio-sim-babble PRIVATE lancio::dataset lancio::sim_core lancio::common
    CLI11::CLI11)
endif()
