# lancio::host_planio — plan/model files on the host: CSV import (`lancio plan import`), JSON (`lancio inspect`).
add_library(lancio_host_planio STATIC src/planio.cpp)
add_library(lancio::host_planio ALIAS lancio_host_planio)
target_include_directories(lancio_host_planio PUBLIC include)
target_link_libraries(lancio_host_planio PUBLIC lancio::common nlohmann_json::nlohmann_json)
target_compile_features(lancio_host_planio PUBLIC cxx_std_20)
