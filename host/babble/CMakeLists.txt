# lancio::babble — `lancio babble`: the trial generator (sums of n random sinusoids per
# joint, deterministic in (seed, i)), the session against lancio-rt (upload, start, telemetry -> Trial,
# interruptions, reset) and the crash-safe dataset it appends to (lancio::dataset). Host only.
add_library(lancio_babble STATIC src/generator.cpp src/throws.cpp src/internal.cpp src/babble.cpp src/stacks.cpp)
add_library(lancio::babble ALIAS lancio_babble)
target_include_directories(lancio_babble PUBLIC include)
target_link_libraries(lancio_babble PUBLIC lancio::common lancio::host_commands lancio::host_client lancio::dataset lancio::throwing
  PRIVATE lancio::config lancio::host_planio lancio::launch CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
target_compile_features(lancio_babble PUBLIC cxx_std_20)
