# lancio_sim_boards: emulation of the eight MC4/BLL motor boards (pure logic, time passed in). See boards.hpp.
add_library(lancio_sim_boards STATIC src/boards.cpp)
add_library(lancio::sim_boards ALIAS lancio_sim_boards)
target_include_directories(lancio_sim_boards PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(lancio_sim_boards PUBLIC lancio::common)
target_compile_features(lancio_sim_boards PUBLIC cxx_std_20)
