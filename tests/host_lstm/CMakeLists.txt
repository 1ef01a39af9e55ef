# Unit tests of the host LSTM (host/lstm) and model selection (host/select): finite-difference gradients
# (weights and commands), host forward vs the firmware's LstmKernel, training, early stopping,
# determinism, selection.
find_package(nlohmann_json 3 REQUIRED)
find_package(fmt REQUIRED)
find_package(CLI11 REQUIRED)
add_executable(host_lstm_test lstm_test.cpp train_test.cpp select_test.cpp)
target_link_libraries(host_lstm_test PRIVATE lancio::host_lstm lancio::host_select lancio::dataset
  nlohmann_json::nlohmann_json fmt::fmt GTest::gtest_main)
gtest_discover_tests(host_lstm_test TEST_PREFIX "host_lstm." PROPERTIES LABELS host DISCOVERY_TIMEOUT 60)

# lancio-lstm-synth: writes a synthetic babbling dataset (synthetic.hpp) for timing `train lstm` / `select`.
add_executable(lancio-lstm-synth synth_main.cpp)
target_link_libraries(lancio-lstm-synth PRIVATE lancio::dataset)

# `lancio select` over two MPI ranks against one process, and a rank killed mid-search (select_mpi.sh). Only
# when host/select was built with MPI (libopenmpi-dev) and mpirun (openmpi-bin) is there.
get_property(_lancio_select_mpi GLOBAL PROPERTY LANCIO_SELECT_MPI)
if(_lancio_select_mpi AND MPIEXEC_EXECUTABLE AND TARGET lancio)
  add_test(NAME select_mpi COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/select_mpi.sh ${MPIEXEC_EXECUTABLE}
    $<TARGET_FILE:lancio> $<TARGET_FILE:lancio-lstm-synth>)
  set_tests_properties(select_mpi PROPERTIES LABELS "host;mpi" TIMEOUT 300)
elseif(NOT _lancio_select_mpi)
  message(STATUS "tests: no MPI build of host/select, select_mpi is not run")
endif()
