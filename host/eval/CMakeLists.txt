# lancio::eval — one-step / free-run evaluation through the firmware kernel, SVG plots; and
# lancio::learning_cli — the `dataset`, `train`, `eval` subcommands for host/cli (see learning_cli.hpp).
add_library(lancio_eval STATIC src/eval.cpp)
add_library(lancio::eval ALIAS lancio_eval)
target_include_directories(lancio_eval PUBLIC include)
target_link_libraries(lancio_eval PUBLIC lancio::dataset lancio::common PRIVATE fmt::fmt nlohmann_json::nlohmann_json)
target_compile_features(lancio_eval PUBLIC cxx_std_20)

add_library(lancio_learning_cli STATIC src/learning_cli.cpp)
add_library(lancio::learning_cli ALIAS lancio_learning_cli)
target_include_directories(lancio_learning_cli PUBLIC include)
target_link_libraries(lancio_learning_cli PUBLIC lancio::host_commands CLI11::CLI11 lancio::narx lancio::eval lancio::dataset)

