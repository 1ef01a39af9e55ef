# lancio::narx — NARX forward model on the host: forward pass and gradients (weights; commands of a closed-loop
# rollout by BPTT, for the planner), open-loop then closed-loop Levenberg-Marquardt training, `lancio train narx`.
add_library(lancio_narx STATIC src/narx.cpp)
add_library(lancio::narx ALIAS lancio_narx)
target_include_directories(lancio_narx PUBLIC include)
target_link_libraries(lancio_narx PUBLIC lancio::dataset lancio::common Eigen3::Eigen
  PRIVATE fmt::fmt nlohmann_json::nlohmann_json Threads::Threads)
target_compile_features(lancio_narx PUBLIC cxx_std_20)
