# lancio::dataset — babbling datasets: crash-safe append-only trial file, reader, seeded split, CSV export,
# and the `lancio dataset info|export-csv|split` entry points.
add_library(lancio_dataset STATIC src/dataset.cpp)
add_library(lancio::dataset ALIAS lancio_dataset)
target_include_directories(lancio_dataset PUBLIC include)
target_link_libraries(lancio_dataset PUBLIC lancio::common lancio::host_commands PRIVATE fmt::fmt nlohmann_json::nlohmann_json)
target_compile_features(lancio_dataset PUBLIC cxx_std_20)
