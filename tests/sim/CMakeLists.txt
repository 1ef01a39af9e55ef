# In-process tests of the simulator: ODE arm, board emulation, simulator core (no CAN needed).
foreach(part arm boards sim)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
