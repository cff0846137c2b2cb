# (layer: eval) The relations metric of Kümmerle et al., its readers, plots and the map overview.
find_package(nlohmann_json REQUIRED)
find_package(fmt REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)
find_package(yaml-cpp REQUIRED)

add_library(dgmap_eval
  map_image.cc
  metric.cc
  report_files.cc
  text_input.cc
  trajectory_io.cc)
target_link_libraries(dgmap_eval
  PUBLIC dgmap_geometry nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt ZLIB::ZLIB PNG::PNG yaml-cpp dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_eval)

dgmap_test(eval_test
  SOURCES metric_test.cc trajectory_io_test.cc report_files_test.cc datasets_test.cc
  LIBS dgmap_eval ZLIB::ZLIB)

# The command line end to end (the dgmap program is defined later, in src/apps).
add_test(NAME eval_command_test
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/eval_command_test.sh $<TARGET_FILE:dgmap>)
