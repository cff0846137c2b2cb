# Micro-benchmarks (Google Benchmark); end-to-end figures come from scripts/bench.
find_package(benchmark REQUIRED)
add_executable(core_bench core_bench.cc)
target_link_libraries(core_bench PRIVATE dgmap_filter benchmark::benchmark dgmap_warnings)
set_target_properties(core_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
# A window of a SLAM run under callgrind (or its CPU time and map memory per window natively).
add_executable(slam_window slam_window.cc)
target_link_libraries(slam_window PRIVATE dgmap_filter dgmap_io dgmap_config dgmap_warnings)
set_target_properties(slam_window PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
