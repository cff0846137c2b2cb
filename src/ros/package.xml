<?xml version="1.0"?>
<!-- Makes dgmap a ROS package, so that `roslaunch dgmap slam_gmapping.launch` finds dgmap_node
     (the build tree has one in BUILD/ros_package/dgmap; `make install` puts it in share/dgmap). -->
<package format="2">
  <name>dgmap</name>
  <version>0.1.0</version>
  <description>dgmap_node: GMapping SLAM, a drop-in replacement for slam_gmapping whose
    per-particle scan matching can run on other computers.</description>
  <maintainer email="dgmap@localhost">dgmap</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>roscpp</depend>
  <depend>tf2_ros</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
</package>
