# Benchmarks (Google Benchmark). Run by hand; figures go to docs/performance.md with the command.
add_executable(inference_bench inference_bench.cpp)
target_link_libraries(inference_bench PRIVATE lancio::common benchmark::benchmark)
