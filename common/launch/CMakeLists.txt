# lancio::launch — lancio-sim and lancio-rt as child processes: start (fork/exec, own process group, parent-death
# signal), find the binaries, build their command lines, wait until ready, stop. The launcher under `lancio stack`,
# the experiments' own stack and the HIL client's lancio-sim. Host and test tooling: the firmware never links it.
add_library(lancio_launch STATIC src/child.cpp src/programs.cpp)
add_library(lancio::launch ALIAS lancio_launch)
target_include_directories(lancio_launch PUBLIC include)
target_compile_features(lancio_launch PUBLIC cxx_std_20)
