# HIL test bed: ODE arm model, board emulation, the lancio-sim binary, the bus-master client and demo, and
# with-vcan (a script, not a target).
find_package(PkgConfig REQUIRED)
pkg_check_modules(ODE REQUIRED IMPORTED_TARGET ode)
foreach(module arm boards sim client demo)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
