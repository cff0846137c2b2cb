# (layer: ros) dgmap_node, a drop-in replacement for the slam_gmapping ROS 1 node.
#
# ROS 1 message headers do not compile as C++20, so the ROS glue (dgmap_node.cc) is built as C++17
# and reaches the C++20 core only through the plain structs of slam_bridge.h. The bridge needs no
# ROS and is always built and tested; the node is built when Debian's ROS packages are found.

add_library(dgmap_ros_bridge slam_bridge.cc)
# PRIVATE: the core's C++20 requirements must not reach the C++17 node through this target.
target_link_libraries(dgmap_ros_bridge PRIVATE dgmap_run dgmap_warnings)
dgmap_test(ros_bridge_test SOURCES slam_bridge_test.cc
  LIBS dgmap_ros_bridge dgmap_run Threads::Threads)
add_dependencies(ros_bridge_test dgmap)  # the workers it spawns

if(NOT DGMAP_WITH_ROS)
  return()
endif()

set(DGMAP_ROS_NODE_PACKAGES roscpp tf2_ros sensor_msgs nav_msgs std_msgs geometry_msgs)

# find_package(catkin COMPONENTS …) as a catkin package would call it, inside a function so that
# its side effects stay here. catkin's config (loaded by find_package(catkin) and by the config of
# every ROS message package) would otherwise turn BUILD_SHARED_LIBS on as a cache option for the
# whole build (it only does when the variable is undefined), add test targets, and run a python
# that must import catkin_pkg and em (the python3 first on PATH may be a pyenv build without
# them: then the node is skipped instead of the configure failing). What still leaks: ~30 empty
# <msg>_generate_messages_* custom targets and a few CATKIN_*/PYTHON_* cache entries, all inert,
# and devel/ and catkin_generated/ in the build tree. No other directory may load catkin (it
# defines global targets once).
function(dgmap_find_ros_node_packages)
  set(DGMAP_ROS_NODE_FOUND OFF PARENT_SCOPE)
  set(candidates)
  if(PYTHON_EXECUTABLE)
    list(APPEND candidates "${PYTHON_EXECUTABLE}")
  endif()
  list(APPEND candidates /usr/bin/python3)
  set(python)
  foreach(candidate IN LISTS candidates)
    execute_process(COMMAND "${candidate}" -c "import catkin_pkg, em"
      RESULT_VARIABLE status OUTPUT_QUIET ERROR_QUIET)
    if(status EQUAL 0)
      set(python "${candidate}")
      break()
    endif()
  endforeach()
  if(NOT python)
    message(STATUS "dgmap_node: no python3 that imports catkin_pkg and em: not built")
    return()
  endif()
  set(PYTHON_EXECUTABLE "${python}" CACHE FILEPATH "Python for catkin's CMake code" FORCE)

  set(BUILD_SHARED_LIBS OFF)
  set(CATKIN_ENABLE_TESTING OFF)
  find_package(catkin QUIET COMPONENTS ${DGMAP_ROS_NODE_PACKAGES})
  if(NOT catkin_FOUND)
    message(STATUS "dgmap_node: catkin not found: not built")
    return()
  endif()
  foreach(package IN LISTS DGMAP_ROS_NODE_PACKAGES)
    if(NOT ${package}_FOUND)
      message(STATUS "dgmap_node: ROS package ${package} not found: not built")
      return()
    endif()
  endforeach()
  set(DGMAP_ROS_NODE_FOUND ON PARENT_SCOPE)
  set(DGMAP_ROS_NODE_INCLUDE_DIRS "${catkin_INCLUDE_DIRS}" PARENT_SCOPE)
  set(DGMAP_ROS_NODE_LIBRARIES "${catkin_LIBRARIES}" PARENT_SCOPE)
endfunction()
dgmap_find_ros_node_packages()
if(NOT DGMAP_ROS_NODE_FOUND)
  return()
endif()
message(STATUS "dgmap_node: with the ROS 1 node")

# Imported, so that ROS's headers are system headers and do not meet -Werror.
add_library(dgmap_ros_node_dependencies INTERFACE IMPORTED)
target_include_directories(dgmap_ros_node_dependencies INTERFACE ${DGMAP_ROS_NODE_INCLUDE_DIRS})
target_link_libraries(dgmap_ros_node_dependencies INTERFACE ${DGMAP_ROS_NODE_LIBRARIES})

add_executable(dgmap_node dgmap_node.cc)
set_target_properties(dgmap_node PROPERTIES
  CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON
  RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_link_libraries(dgmap_node PRIVATE
  dgmap_ros_bridge dgmap_realtime dgmap_ros_node_dependencies Threads::Threads dgmap_warnings)

# A ROS package "dgmap" in the build tree, so that roslaunch finds the node and its launch files:
#   ROS_PACKAGE_PATH=BUILD/ros_package:/usr/share roslaunch dgmap slam_gmapping.launch
set(DGMAP_ROS_PACKAGE_DIR ${PROJECT_BINARY_DIR}/ros_package/dgmap)
configure_file(package.xml ${DGMAP_ROS_PACKAGE_DIR}/package.xml COPYONLY)
foreach(launch slam_gmapping main_robot helper_robot)
  configure_file(launch/${launch}.launch ${DGMAP_ROS_PACKAGE_DIR}/launch/${launch}.launch COPYONLY)
endforeach()
file(CREATE_LINK ${PROJECT_BINARY_DIR}/dgmap_node ${DGMAP_ROS_PACKAGE_DIR}/dgmap_node SYMBOLIC)
# helper_robot.launch runs `dgmap worker`; main_robot.launch's spawn_workers runs it too.
file(CREATE_LINK ${PROJECT_BINARY_DIR}/dgmap ${DGMAP_ROS_PACKAGE_DIR}/dgmap SYMBOLIC)

# Installed the way Debian's ROS packages are (node in lib/<package>, package.xml and launch files
# in share/<package>), so that with the prefix /usr `roslaunch dgmap slam_gmapping.launch` works.
install(TARGETS dgmap_node RUNTIME DESTINATION lib/dgmap)
# `dgmap` (installed in bin) beside the node too, for roslaunch (helper_robot.launch) and
# ~spawn_workers.
install(CODE "file(CREATE_LINK ../../bin/dgmap \$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/lib/dgmap/dgmap SYMBOLIC)")
install(FILES package.xml DESTINATION share/dgmap)
install(DIRECTORY launch DESTINATION share/dgmap)

# The node against a real roscore and `rosbag play`, compared with `dgmap run` on the same scans.
add_test(NAME ros_node_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/node_test.py
    --dgmap $<TARGET_FILE:dgmap> --node $<TARGET_FILE:dgmap_node>
    --package-path ${PROJECT_BINARY_DIR}/ros_package)
set_tests_properties(ros_node_test PROPERTIES
  ENVIRONMENT "DGMAP_DATASETS=${DGMAP_DATASETS_DIR}"
  TIMEOUT 300
  SKIP_RETURN_CODE 77)

# A weak main robot (a CPU cgroup) in real time: classical against Stateful with two spawned
# helpers; skipped (77) without root or CPU cgroups.
add_test(NAME ros_node_realtime_test
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/node_test.py --case realtime
    --dgmap $<TARGET_FILE:dgmap> --node $<TARGET_FILE:dgmap_node>
    --package-path ${PROJECT_BINARY_DIR}/ros_package)
set_tests_properties(ros_node_realtime_test PROPERTIES
  ENVIRONMENT "DGMAP_DATASETS=${DGMAP_DATASETS_DIR}"
  TIMEOUT 600
  SKIP_RETURN_CODE 77)
