# lancio::host_commands — what every host module's verbs share: the exit codes (exit_code.hpp) and the registry
# the modules add their verbs to (commands.hpp). Below every module, so no module links the CLI itself.
add_library(lancio_host_commands STATIC src/commands.cpp)
add_library(lancio::host_commands ALIAS lancio_host_commands)
target_include_directories(lancio_host_commands PUBLIC include)
target_link_libraries(lancio_host_commands PUBLIC lancio::host_client CLI11::CLI11)
target_compile_features(lancio_host_commands PUBLIC cxx_std_20)

# lancio — the CLI (CLI11, nlohmann-json, fmt). cli_main() is a library so tests can run commands in-process.
add_library(lancio_host_cli STATIC src/cli.cpp)
add_library(lancio::host_cli ALIAS lancio_host_cli)
target_include_directories(lancio_host_cli PUBLIC include)
target_link_libraries(lancio_host_cli PUBLIC lancio::host_commands lancio::host_client lancio::host_planio
  PRIVATE lancio::launch lancio::learning_cli lancio::host_lstm lancio::host_select lancio::babble lancio::planner lancio::experiment CLI11::CLI11 fmt::fmt Threads::Threads)
add_executable(lancio src/main.cpp)
target_link_libraries(lancio PRIVATE lancio::host_cli)
install(TARGETS lancio RUNTIME DESTINATION bin COMPONENT host)  # the .deb package lancio (packaging/)
