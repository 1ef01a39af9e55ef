# lancio::host_select — `lancio select narx|lstm`: random search, leaderboard, best model. NARX needs the
# NARX trainer (lancio::narx); without it `select narx` reports that it is unavailable.
add_library(lancio_host_select STATIC src/select.cpp)
add_library(lancio::host_select ALIAS lancio_host_select)
target_include_directories(lancio_host_select PUBLIC include)
target_link_libraries(lancio_host_select PUBLIC lancio::common lancio::host_lstm CLI11::CLI11
  nlohmann_json::nlohmann_json PRIVATE lancio::dataset fmt::fmt Threads::Threads)
if(TARGET lancio::narx)
  target_link_libraries(lancio_host_select PRIVATE lancio::narx)
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_NARX=1)
else()
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_NARX=0)
  message(STATUS "host/select: lancio::narx not found, `lancio select narx` will report it is unavailable")
endif()
target_compile_features(lancio_host_select PUBLIC cxx_std_20)

