# lancio::host_lstm — the host LSTM (forward, BPTT, planner Rollout), its training (truncated BPTT, Adam with
# L2 weight decay, early stopping) and `lancio train lstm`.
add_library(lancio_host_lstm STATIC src/lstm.cpp src/train.cpp src/cli.cpp)
add_library(lancio::host_lstm ALIAS lancio_host_lstm)
target_include_directories(lancio_host_lstm PUBLIC include)
target_link_libraries(lancio_host_lstm PUBLIC lancio::common lancio::host_commands lancio::dataset Eigen3::Eigen CLI11::CLI11
  PRIVATE fmt::fmt nlohmann_json::nlohmann_json Threads::Threads)
target_compile_features(lancio_host_lstm PUBLIC cxx_std_20)
