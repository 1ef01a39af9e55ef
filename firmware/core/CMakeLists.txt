# lancio::rt_core — the tick: BoardManager, PlanExecutor, Compensator, Supervisor, Controller; the loop-side mailbox
# (mailbox.hpp, header-only, what the command server codes against). Real-time safe after configure.
add_library(lancio_rt_core src/board_manager.cpp src/supervisor.cpp src/plan_executor.cpp src/compensator.cpp
                           src/controller.cpp)
add_library(lancio::rt_core ALIAS lancio_rt_core)
target_include_directories(lancio_rt_core PUBLIC include)
target_link_libraries(lancio_rt_core PUBLIC lancio::common lancio::rt_telemetry Eigen3::Eigen Threads::Threads)
# Eigen's runtime allocation check is compiled in (it only acts when a test turns it on).
target_compile_definitions(lancio_rt_core PUBLIC EIGEN_RUNTIME_NO_MALLOC)

