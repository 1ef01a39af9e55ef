# lancio::throwing — the throw primitive, ballistics, the release-delay quadrature, the landing calibration and
# the envelope geometry: what the throw planner, throw babbling, the envelope and the experiments share.
add_library(lancio_throwing STATIC src/throwing.cpp)
add_library(lancio::throwing ALIAS lancio_throwing)
target_include_directories(lancio_throwing PUBLIC include)
target_link_libraries(lancio_throwing PUBLIC Eigen3::Eigen PRIVATE lancio::common fmt::fmt nlohmann_json::nlohmann_json)
target_compile_features(lancio_throwing PUBLIC cxx_std_20)
