# Highway (libhwy-dev) compiles the beam kernel for every instruction set; beam_kernel.cc picks one
# at run time. Only its headers are used (see beam_kernel.cc for why not libhwy.so).
find_package(hwy REQUIRED)
add_library(dgmap_matching scan_matcher.cc beam_kernel.cc pose_gaussian.cc)
target_include_directories(dgmap_matching SYSTEM PRIVATE $<TARGET_PROPERTY:hwy::hwy,INTERFACE_INCLUDE_DIRECTORIES>)
target_link_libraries(dgmap_matching PUBLIC dgmap_grid PRIVATE dgmap_warnings)
# No fused multiply-adds: every instruction set must round as the scalar code does (same bits).
target_compile_options(dgmap_matching PRIVATE -ffp-contract=off)
# Sanitizer trees: only the baseline instruction set (Highway's HWY_COMPILE_ONLY_STATIC; EMU128 on
# x86-64), as every target gives the same bits; Highway's AVX-512/AVX2/SSE4 copies at -O3 under
# ASan took beam_kernel.cc more than 11 minutes to compile. The vector targets are tested in the
# ordinary build (beam_kernel_test compares each runnable one with the scalar search).
if(DGMAP_SANITIZE)
  target_compile_definitions(dgmap_matching PRIVATE HWY_COMPILE_ONLY_STATIC)
endif()
dgmap_test(matching_test SOURCES scan_matcher_test.cc pose_gaussian_test.cc LIBS dgmap_matching)
dgmap_test(beam_kernel_test SOURCES beam_kernel_test.cc LIBS dgmap_matching)
