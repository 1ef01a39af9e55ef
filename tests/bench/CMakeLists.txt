# Benchmarks (Google Benchmark). Run by hand; figures go to docs/performance.md with the command.
add_executable(inference_bench inference_bench.cpp)
target_link_libraries(inference_bench PRIVATE lancio::common benchmark::benchmark)

# lancio-rt: per-tick compute of Controller::tick on the fake robot (NARX, LSTM-41, plan only), and the loop's
# wake-up latency (its PeriodicTimer, SCHED_FIFO + mlockall) to set beside cyclictest (wakeup_compare.sh).
if(TARGET lancio_rt_core)
  add_executable(rt_tick_bench rt_tick_bench.cpp)
  target_link_libraries(rt_tick_bench PRIVATE lancio::rt_core benchmark::benchmark)

  add_executable(wakeup_latency wakeup_latency.cpp)
  target_include_directories(wakeup_latency PRIVATE ${PROJECT_SOURCE_DIR}/firmware/app/include)
  target_link_libraries(wakeup_latency PRIVATE lancio::rt_core Threads::Threads)
endif()

# The learned model's input Jacobian (what the online error compensation uses) against the arm's forward-kinematics
# Jacobian, along recorded trials (run by hand: jacobian_compare MODEL DATASET).
if(TARGET lancio_sim_arm AND TARGET lancio_dataset AND TARGET lancio_host_planio)
  add_executable(jacobian_compare jacobian_compare.cpp)
  target_link_libraries(jacobian_compare PRIVATE lancio::common lancio::sim_arm lancio::dataset lancio::host_planio)
endif()
