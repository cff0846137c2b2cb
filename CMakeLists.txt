cmake_minimum_required(VERSION 3.25)
project(dgmap VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(DGMAP_WITH_ROS "Build the ROS 1 bag reader and node when Debian's ROS packages are found" ON)

# Sanitizer builds (scripts/test-sanitize, `make test-sanitize`): every target of the tree, our
# libraries and tests and the `dgmap` the tests spawn, is instrumented. GCC or Clang.
# -O1 (after the build type's -O3, so it wins): the sanitizers' advice, with whole stacks in the
# reports (little inlining across them) and a much cheaper compile than -O3; the SIMD kernel is
# compiled for the baseline instruction set only (src/matching/CMakeLists.txt).
set(DGMAP_SANITIZE "" CACHE STRING "Instrument the build: address (ASan + UBSan) or thread (TSan)")
set_property(CACHE DGMAP_SANITIZE PROPERTY STRINGS "" address thread)
if(DGMAP_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g1 -O1)
  add_link_options(-fsanitize=address,undefined)
elseif(DGMAP_SANITIZE STREQUAL "thread")
  # (No std::atomic_thread_fence is compiled here, which TSan does not model and GCC warns of:
  # grid/occupancy_grid.cc's copy-on-write takes its acquire another way in this tree.)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer -g1 -O1)
  add_link_options(-fsanitize=thread)
elseif(NOT DGMAP_SANITIZE STREQUAL "")
  message(FATAL_ERROR "DGMAP_SANITIZE must be address or thread, not '${DGMAP_SANITIZE}'")
endif()

# libFuzzer targets (fuzz/, scripts/fuzz): Clang only; the libraries are built with coverage
# instrumentation, ASan and UBSan. Build only the fuzz_* targets of such a tree.
option(DGMAP_FUZZ "Build the libFuzzer targets of fuzz/ (needs Clang)" OFF)
if(DGMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DGMAP_FUZZ needs Clang: -DCMAKE_CXX_COMPILER=clang++-14")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=address,undefined)
endif()

# Warnings as errors on our own targets only (dependencies' headers are system includes).
add_library(dgmap_warnings INTERFACE)
target_compile_options(dgmap_warnings INTERFACE -Wall -Wextra -Wpedantic -Werror)

enable_testing()
find_package(GTest REQUIRED)
find_package(Threads REQUIRED)

# Adds a GoogleTest executable registered with ctest. Usage: dgmap_test(NAME SOURCES... LIBS ...)
# Tests find the datasets and the source tree through testing/paths.h (DGMAP_DATASETS overrides).
function(dgmap_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main dgmap_warnings)
  target_compile_definitions(${name} PRIVATE
    DGMAP_DEFAULT_DATASETS="${DGMAP_DATASETS_DIR}"
    DGMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    DGMAP_BINARY_DIR="${PROJECT_BINARY_DIR}")
  # Each test is labelled with its executable's name (ctest -L io_test; scripts/test-sanitize).
  # A test that skips itself (GTEST_SKIP: not root, no netem) is reported by ctest as skipped,
  # not as passed.
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "DGMAP_DATASETS=${DGMAP_DATASETS_DIR}" LABELS ${name}
      SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
endfunction()
include(GoogleTest)

# Where the benchmark datasets live; overridable by the DGMAP_DATASETS environment variable.
if(DEFINED ENV{DGMAP_DATASETS})
  set(DGMAP_DATASETS_DIR "$ENV{DGMAP_DATASETS}")
else()
  set(DGMAP_DATASETS_DIR "${PROJECT_SOURCE_DIR}/../shared/datasets")
endif()

include_directories(${PROJECT_SOURCE_DIR}/src)

# Everything the `dgmap` program links; each layer adds itself here.
add_library(dgmap_app_libraries INTERFACE)

add_subdirectory(src/geometry)
add_subdirectory(src/grid)
add_subdirectory(src/matching)
add_subdirectory(src/filter)
add_subdirectory(src/config)
add_subdirectory(src/io)
add_subdirectory(src/eval)
add_subdirectory(src/sim)
add_subdirectory(src/report)
add_subdirectory(src/security)
add_subdirectory(src/realtime)
add_subdirectory(src/transport)
add_subdirectory(src/apps)
add_subdirectory(src/ros)
add_subdirectory(bench)
add_subdirectory(fuzz)
add_subdirectory(src/testing)
