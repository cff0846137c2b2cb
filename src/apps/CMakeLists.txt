find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
# spdlog as the compiled library, as the layers use it: a header-only copy in the program would
# hold a second logger registry, and its lines would ignore LogToStandardError (stdout, --quiet).
find_package(spdlog REQUIRED)
# Every *_command.cc registers one sub-command of `dgmap` (see command.h).
file(GLOB DGMAP_COMMAND_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_command.cc)
# Starting `dgmap worker` processes (--spawn-workers, and the transport tests).
add_library(dgmap_worker_process worker_process.cc)
target_link_libraries(dgmap_worker_process PRIVATE dgmap_warnings)
add_library(dgmap_run run_pipeline.cc realtime_replay.cc backend_factory.cc progress.cc stop_signals.cc
  process_setup.cc)
target_compile_definitions(dgmap_run PRIVATE DGMAP_VERSION="${PROJECT_VERSION}")
target_link_libraries(dgmap_run PUBLIC dgmap_app_libraries dgmap_worker_process spdlog::spdlog
  PRIVATE dgmap_warnings)
add_executable(dgmap dgmap_main.cc ${DGMAP_COMMAND_SOURCES})
target_compile_definitions(dgmap PRIVATE DGMAP_VERSION="${PROJECT_VERSION}")
target_link_libraries(dgmap PRIVATE dgmap_run dgmap_app_libraries CLI11::CLI11 dgmap_warnings)
# The libraries the commands use; each layer's CMakeLists adds itself with
# target_link_libraries(dgmap_app_libraries INTERFACE <target>).
set_target_properties(dgmap PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
install(TARGETS dgmap RUNTIME DESTINATION bin)
dgmap_test(run_test SOURCES run_pipeline_test.cc realtime_replay_test.cc LIBS dgmap_run)
dgmap_test(run_command_test SOURCES run_command_test.cc LIBS nlohmann_json::nlohmann_json)
add_dependencies(run_command_test dgmap)

# The simulator issue's acceptance (office, N = 30), through the program: simulate, run, eval.
dgmap_test(office_accuracy_test SOURCES office_accuracy_test.cc LIBS dgmap_report dgmap_eval)
add_dependencies(office_accuracy_test dgmap)

dgmap_test(keygen_command_test SOURCES keygen_command_test.cc LIBS dgmap_security)
add_dependencies(keygen_command_test dgmap)

# Issue 15's failure class: the corridor world with heading-drift odometry, through the program.
dgmap_test(corridor_accuracy_test SOURCES corridor_accuracy_test.cc LIBS nlohmann_json::nlohmann_json)
add_dependencies(corridor_accuracy_test dgmap)

dgmap_test(stop_signals_test SOURCES stop_signals_test.cc LIBS dgmap_run)
add_dependencies(stop_signals_test dgmap)

# scripts/team (the emulated robot team: CPU cgroups, network namespaces, shaped links) on this
# machine; skipped (77) without root, CPU cgroups or network namespaces.
add_test(NAME team_test
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/scripts/team_test --build ${PROJECT_BINARY_DIR})
set_tests_properties(team_test PROPERTIES
  ENVIRONMENT "DGMAP_DATASETS=${DGMAP_DATASETS_DIR}" TIMEOUT 600 SKIP_RETURN_CODE 77)
