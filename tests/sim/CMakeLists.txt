# In-process tests of the simulator: ODE arm, board emulation, simulator core (no CAN needed).
add_subdirectory(arm)
add_subdirectory(boards)
add_subdirectory(sim)
