# lancio::narx — NARX forward model on the host: the network and its closed-loop rollouts with gradients
# (weights; commands by BPTT, for the planner) in src/narx.cpp, open-loop then closed-loop Levenberg-Marquardt
# training in src/train.cpp, `lancio train narx` in src/cli.cpp.
add_library(lancio_narx STATIC src/narx.cpp src/train.cpp src/cli.cpp)
add_library(lancio::narx ALIAS lancio_narx)
target_include_directories(lancio_narx PUBLIC include)
target_link_libraries(lancio_narx PUBLIC lancio::dataset lancio::common Eigen3::Eigen
  PRIVATE fmt::fmt nlohmann_json::nlohmann_json Threads::Threads)
target_compile_features(lancio_narx PUBLIC cxx_std_20)
