# lancio::config — lancio-rt's configuration file: one TOML loader and one validation, linked by lancio-rt and by
# the host binaries that need the arm (planner, babbling, experiments, lancio-sim). Needs the toml++ headers
# (header-only use), which the firmware cross build has too.
find_path(LANCIO_CONFIG_TOMLPP_INCLUDE toml++/toml.h)
if(NOT LANCIO_CONFIG_TOMLPP_INCLUDE)
  message(FATAL_ERROR "common/config needs toml++ (libtomlplusplus-dev): run `make deps`")
endif()
add_library(lancio_config STATIC src/rt_config_file.cpp)
add_library(lancio::config ALIAS lancio_config)
target_include_directories(lancio_config PUBLIC include)
target_include_directories(lancio_config SYSTEM PRIVATE ${LANCIO_CONFIG_TOMLPP_INCLUDE})
target_link_libraries(lancio_config PUBLIC lancio::common)
