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
