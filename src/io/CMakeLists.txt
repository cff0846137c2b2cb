# (layer: io) Log readers (CARMEN text logs, ROS 1 bags) and writers (CARMEN logs, map_server
# maps, PNG images). Depends on geometry and grid only.
find_package(ZLIB REQUIRED)
find_package(PNG REQUIRED)

add_library(dgmap_io
  atomic_file.cc
  beam_layout.cc
  carmen_reader.cc
  carmen_writer.cc
  line_reader.cc
  log_reader.cc
  map_writer.cc
  odometry_interpolation.cc
  packed_ranges.cc)
target_link_libraries(dgmap_io
  PUBLIC dgmap_geometry dgmap_grid
  PRIVATE ZLIB::ZLIB PNG::PNG dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_io)

# The bag reader needs Debian's ROS 1 packages; without them ReadBag throws "built without ROS bag
# support". Only rosbag_storage and roscpp_serialization are found as packages: the message
# packages (sensor_msgs, nav_msgs, tf2_msgs) are header-only, and their catkin configs load catkin
# itself, which turns BUILD_SHARED_LIBS on for the whole build and adds dozens of targets, so only
# their headers are looked up. The catkin-style results (<name>_INCLUDE_DIRS / _LIBRARIES) are
# wrapped into one imported target, dgmap::ros_bag (GLOBAL, so that the ROS node can link it too).
set(DGMAP_IO_HAS_BAG OFF)
if(DGMAP_WITH_ROS)
  # rosbag_storage → pluginlib → ament would otherwise add an `uninstall` target to our build.
  set(AMENT_CMAKE_UNINSTALL_TARGET OFF)
  find_package(rosbag_storage QUIET)
  find_package(roscpp_serialization QUIET)
  find_path(DGMAP_SENSOR_MSGS_INCLUDE_DIR sensor_msgs/LaserScan.h)
  find_path(DGMAP_NAV_MSGS_INCLUDE_DIR nav_msgs/Odometry.h)
  find_path(DGMAP_TF2_MSGS_INCLUDE_DIR tf2_msgs/TFMessage.h)
  if(rosbag_storage_FOUND AND roscpp_serialization_FOUND AND DGMAP_SENSOR_MSGS_INCLUDE_DIR
     AND DGMAP_NAV_MSGS_INCLUDE_DIR AND DGMAP_TF2_MSGS_INCLUDE_DIR)
    set(DGMAP_IO_HAS_BAG ON)
  else()
    message(STATUS "dgmap_io: rosbag_storage, roscpp_serialization or the sensor_msgs/nav_msgs/"
                   "tf2_msgs headers not found: building without ROS bag support")
  endif()
endif()

if(DGMAP_IO_HAS_BAG)
  message(STATUS "dgmap_io: with ROS bag support")
  if(NOT TARGET dgmap::ros_bag)
    add_library(dgmap_ros_bag INTERFACE IMPORTED GLOBAL)
    # Include directories of imported targets are system headers: ROS's do not pass -Werror.
    target_include_directories(dgmap_ros_bag INTERFACE
      ${rosbag_storage_INCLUDE_DIRS} ${roscpp_serialization_INCLUDE_DIRS}
      ${DGMAP_SENSOR_MSGS_INCLUDE_DIR} ${DGMAP_NAV_MSGS_INCLUDE_DIR} ${DGMAP_TF2_MSGS_INCLUDE_DIR})
    target_link_libraries(dgmap_ros_bag INTERFACE
      ${rosbag_storage_LIBRARIES} ${roscpp_serialization_LIBRARIES})
    add_library(dgmap::ros_bag ALIAS dgmap_ros_bag)
  endif()
  # ROS 1 message headers do not compile as C++20 (std::allocator<void>::rebind is gone), so the
  # one file that includes them is built as C++17 and exposes plain structs (rosbag_access.h).
  add_library(dgmap_io_rosbag_access OBJECT rosbag_access.cc)
  set_target_properties(dgmap_io_rosbag_access PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
  target_link_libraries(dgmap_io_rosbag_access PRIVATE dgmap::ros_bag dgmap_warnings)
  # bag_structure.cc decompresses chunks itself (see bag_structure.h), as rosbag does: bz2 and
  # ROS's lz4 framing (roslz4, which rosbag_storage depends on).
  find_package(BZip2 REQUIRED)
  find_library(DGMAP_ROSLZ4_LIBRARY roslz4 REQUIRED)
  find_path(DGMAP_ROSLZ4_INCLUDE_DIR roslz4/lz4s.h REQUIRED)
  target_sources(dgmap_io PRIVATE bag_reader.cc bag_structure.cc $<TARGET_OBJECTS:dgmap_io_rosbag_access>)
  target_include_directories(dgmap_io SYSTEM PRIVATE ${DGMAP_ROSLZ4_INCLUDE_DIR})
  target_link_libraries(dgmap_io PRIVATE dgmap::ros_bag BZip2::BZip2 ${DGMAP_ROSLZ4_LIBRARY})
else()
  target_sources(dgmap_io PRIVATE bag_reader_unavailable.cc)
endif()

set(DGMAP_IO_TEST_SOURCES
  atomic_file_test.cc
  carmen_reader_test.cc
  carmen_writer_test.cc
  log_reader_test.cc
  map_writer_test.cc
  mutated_input_test.cc
  odometry_interpolation_test.cc
  packed_ranges_test.cc)
if(DGMAP_IO_HAS_BAG)
  # The bag tests write their small bags with rosbag_storage, built as C++17 like rosbag_access.
  add_library(dgmap_io_rosbag_test_writer OBJECT rosbag_test_writer.cc)
  set_target_properties(dgmap_io_rosbag_test_writer PROPERTIES
    CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
  target_link_libraries(dgmap_io_rosbag_test_writer PRIVATE dgmap::ros_bag dgmap_warnings)
  list(APPEND DGMAP_IO_TEST_SOURCES
    bag_reader_test.cc $<TARGET_OBJECTS:dgmap_io_rosbag_test_writer>)
endif()
dgmap_test(io_test SOURCES ${DGMAP_IO_TEST_SOURCES}
  LIBS dgmap_io GTest::gmock ZLIB::ZLIB PNG::PNG)
if(DGMAP_IO_HAS_BAG)
  target_link_libraries(io_test PRIVATE dgmap::ros_bag)
  target_compile_definitions(io_test PRIVATE DGMAP_IO_HAS_BAG)
endif()
# Where the benchmark datasets are when the test runs outside ctest (ctest sets DGMAP_DATASETS).
target_compile_definitions(io_test PRIVATE DGMAP_IO_DEFAULT_DATASETS="${DGMAP_DATASETS_DIR}")
