# lancio::common — the CAN protocol, units and errors (later: plan/model formats, inference kernels).
add_library(lancio_common src/protocol.cpp)
add_library(lancio::common ALIAS lancio_common)
target_include_directories(lancio_common PUBLIC include)
target_link_libraries(lancio_common PUBLIC Eigen3::Eigen)
