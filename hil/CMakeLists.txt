# HIL test bed: ODE arm model, board emulation, the lancio-sim binary, the bus-master client and demo, and
# with-vcan (a script, not a target). Every module is part of the build (a missing folder is a configure error).
find_package(PkgConfig REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
add_subdirectory(arm)
add_subdirectory(boards)
add_subdirectory(sim)
add_subdirectory(client)
add_subdirectory(demo)
