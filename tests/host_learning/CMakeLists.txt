# Unit tests of the learning modules: datasets (round trip, torn and damaged records, resume, split, CSV), NARX
# (finite-difference gradients, host vs firmware kernel, LM on a teacher, determinism), evaluation.
# dataset_corrupt_test: damaged records (bit flips per region, random flips, torn tails, resume, repair, the old
# version 1 format from data/dataset_v1.lncd, written by the code before version 2).
add_executable(host_learning_test dataset_test.cpp dataset_corrupt_test.cpp narx_test.cpp eval_test.cpp)
target_link_libraries(host_learning_test PRIVATE lancio::dataset lancio::narx lancio::eval GTest::gtest_main)
target_compile_definitions(host_learning_test PRIVATE LANCIO_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
gtest_discover_tests(host_learning_test TEST_PREFIX "host_learning." PROPERTIES LABELS host)

# Test utility: a synthetic babbling dataset from the simulated arm (ArmWorld + boards in velocity mode).
if(TARGET lancio_sim_core)
  find_package(CLI11 REQUIRED)
  add_executable(lancio-sim-babble sim_babble.cpp)
  target_link_libraries(lancio-sim-babble PRIVATE lancio::dataset lancio::sim_core lancio::common
    CLI11::CLI11)
endif()
