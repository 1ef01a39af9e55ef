# lancio::experiment — `lancio experiment reach|throw`: plans through lancio::planner, runs them
# on lancio-rt (a running one, or lancio-sim + lancio-rt started as child processes by lancio::launch), records the CAN bus
# (lancio::socketcan, listen only) and measures from that log, results.json, report.md, SVG plots. Host only.
add_library(lancio_experiment STATIC
  src/targets.cpp src/canlog.cpp src/results.cpp src/report.cpp src/svg.cpp
  src/recorder.cpp src/stack.cpp src/runner.cpp src/experiment.cpp src/sigint.cpp src/throw_jobs.cpp src/stack_cli.cpp)
add_library(lancio::experiment ALIAS lancio_experiment)
target_include_directories(lancio_experiment PUBLIC include)
target_link_libraries(lancio_experiment PUBLIC lancio::common lancio::host_commands lancio::host_client
  PRIVATE lancio::launch lancio::planner lancio::throwing lancio::dataset lancio::host_planio lancio::socketcan CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json
  Threads::Threads)
target_compile_features(lancio_experiment PUBLIC cxx_std_20)
