# Micro-benchmarks (Google Benchmark); end-to-end figures come from scripts/bench.
find_package(benchmark REQUIRED)
add_executable(core_bench core_bench.cc)
target_link_libraries(core_bench PRIVATE dgmap_filter benchmark::benchmark dgmap_warnings)
set_target_properties(core_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
