# HIL test bed: ODE arm model, board emulation, the lancio-sim binary, and with-vcan.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
add_subdirectory(arm)
add_subdirectory(boards)
add_subdirectory(sim)
