# lancio_sim_arm: ODE model of the iCub left arm (7 DOF), kinematic hand, ball. See README.md.
add_library(lancio_sim_arm STATIC src/arm_world.cpp src/kinematics.cpp)
add_library(lancio::sim_arm ALIAS lancio_sim_arm)
target_include_directories(lancio_sim_arm PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(lancio_sim_arm PUBLIC lancio::common Eigen3::Eigen PRIVATE PkgConfig::ODE)
target_compile_features(lancio_sim_arm PUBLIC cxx_std_20)
