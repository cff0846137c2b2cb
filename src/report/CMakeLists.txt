# (layer: report) The HTML report of one or more runs: reads `dgmap run` directories, draws the
# trajectories over the map and the per-scan times, and uses eval for the relation errors.
find_package(fmt REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(PNG REQUIRED)

add_library(dgmap_report
  pictures.cc
  report.cc
  run_data.cc)
target_link_libraries(dgmap_report
  PUBLIC dgmap_eval dgmap_io nlohmann_json::nlohmann_json
  PRIVATE fmt::fmt dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_report)

dgmap_test(report_test SOURCES report_test.cc LIBS dgmap_report)

# The report as a browser shows it: a headless Chromium screenshot, checked for the pictures.
add_executable(report_screenshot_check screenshot_check.cc)
target_link_libraries(report_screenshot_check PRIVATE PNG::PNG dgmap_warnings)
add_test(NAME report_screenshot_test
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/report_screenshot_test.sh $<TARGET_FILE:dgmap>
          $<TARGET_FILE:report_screenshot_check>)
set_tests_properties(report_screenshot_test PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 240)
