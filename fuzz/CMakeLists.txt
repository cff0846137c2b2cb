# Fuzz targets: one file NAME_fuzz.cc each (see fuzz_target.h), with its seeds in corpus/NAME/.
# With -DDGMAP_FUZZ=ON (Clang) each becomes the libFuzzer program fuzz_NAME; in the ordinary build
# all of them go into fuzz_replay_test, which runs every corpus file through its target.
file(GLOB DGMAP_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cc)
# What the targets may call; a target for the transport adds dgmap_transport here.
set(DGMAP_FUZZ_LIBRARIES dgmap_io dgmap_transport)

# The generated seeds of map_bundle and worker_session (seeds.cc): `fuzz_seeds fuzz/corpus`
# (re)writes them; fuzz_replay_test checks that the committed ones are current.
add_library(dgmap_fuzz_seeds STATIC seeds.cc)
target_link_libraries(dgmap_fuzz_seeds PUBLIC dgmap_transport PRIVATE dgmap_warnings)
target_include_directories(dgmap_fuzz_seeds PUBLIC ${PROJECT_SOURCE_DIR})  # "fuzz/…"
add_executable(fuzz_seeds seeds_main.cc)
target_link_libraries(fuzz_seeds PRIVATE dgmap_fuzz_seeds dgmap_warnings)

if(DGMAP_FUZZ)
  foreach(source ${DGMAP_FUZZ_SOURCES})
    get_filename_component(stem ${source} NAME_WE)
    string(REGEX REPLACE "_fuzz$" "" name ${stem})
    add_executable(fuzz_${name} ${source})
    target_compile_definitions(fuzz_${name} PRIVATE DGMAP_FUZZING)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
    target_link_libraries(fuzz_${name} PRIVATE ${DGMAP_FUZZ_LIBRARIES} dgmap_warnings)
    target_include_directories(fuzz_${name} PRIVATE ${PROJECT_SOURCE_DIR})  # "fuzz/…"
  endforeach()
else()
  dgmap_test(fuzz_replay_test SOURCES replay_test.cc ${DGMAP_FUZZ_SOURCES}
    LIBS ${DGMAP_FUZZ_LIBRARIES} dgmap_fuzz_seeds)
  target_include_directories(fuzz_replay_test PRIVATE ${PROJECT_SOURCE_DIR})  # "fuzz/…"
  target_compile_definitions(fuzz_replay_test PRIVATE
    DGMAP_FUZZ_CORPUS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/corpus")
endif()
