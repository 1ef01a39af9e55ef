# lancio::planner — reach and throw plans by NLopt through the learned models (analytic BPTT gradients),
# `lancio plan reach|throw|bench`.
add_library(lancio_planner STATIC src/model.cpp src/costs.cpp src/planner.cpp src/throw_primitive.cpp src/throw_setup.cpp src/cli.cpp)
add_library(lancio::planner ALIAS lancio_planner)
target_include_directories(lancio_planner PUBLIC include)
target_link_libraries(lancio_planner PUBLIC lancio::common lancio::host_commands lancio::throwing Eigen3::Eigen
  PRIVATE lancio::config lancio::narx lancio::host_lstm lancio::host_planio NLopt::nlopt fmt::fmt nlohmann_json::nlohmann_json)
target_compile_features(lancio_planner PUBLIC cxx_std_20)
