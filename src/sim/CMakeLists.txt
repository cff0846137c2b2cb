# (layer: sim) The simulator: worlds, a robot driving a tour, laser and odometry models, ground
# truth and relations; writes its runs through io (CARMEN log) and eval (TUM). Depends on geometry,
# io and eval.
find_package(PNG REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json REQUIRED)

add_library(dgmap_sim
  builtin_worlds.cc
  controller.cc
  laser.cc
  odometry.cc
  output.cc
  relations.cc
  simulator.cc
  world.cc
  world_files.cc)
target_link_libraries(dgmap_sim
  PUBLIC dgmap_geometry dgmap_io dgmap_eval nlohmann_json::nlohmann_json
  PRIVATE PNG::PNG fmt::fmt dgmap_warnings)

# ROS 1 message headers do not compile as C++20, so the bag writer is built as C++17 and talks to
# the rest through plain structs (bag_writer.h). dgmap::ros_bag is set up by src/io when Debian's
# ROS 1 packages are there; without it `--bag` reports that bags are unavailable.
if(TARGET dgmap::ros_bag)
  add_library(dgmap_sim_bag_writer OBJECT bag_writer.cc)
  set_target_properties(dgmap_sim_bag_writer PROPERTIES
    CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON POSITION_INDEPENDENT_CODE ON)
  target_link_libraries(dgmap_sim_bag_writer PRIVATE dgmap::ros_bag dgmap_warnings)
  target_sources(dgmap_sim PRIVATE $<TARGET_OBJECTS:dgmap_sim_bag_writer>)
  target_link_libraries(dgmap_sim PRIVATE dgmap::ros_bag)
  message(STATUS "dgmap_sim: with ROS bag writing")
else()
  target_sources(dgmap_sim PRIVATE bag_writer_unavailable.cc)
endif()

target_link_libraries(dgmap_app_libraries INTERFACE dgmap_sim)

dgmap_test(sim_test
  SOURCES
    controller_test.cc
    laser_test.cc
    odometry_test.cc
    relations_test.cc
    simulator_test.cc
    world_files_test.cc
    world_test.cc
  LIBS dgmap_sim)
