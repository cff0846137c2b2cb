#pragma once
// Writing a simulated run as a ROS 1 bag, through plain structs. ROS 1's message headers do not
// compile as C++20 (std::allocator<void>::rebind is gone), so the one file that includes them,
// bag_writer.cc, is built as C++17 and this header must stay C++17 too.

#include <array>
#include <string>
#include <vector>

namespace dgmap::sim::bag {

struct Scan {  // sensor_msgs/LaserScan on /scan, frame "laser"
  double stamp = 0.0;
  float angle_min = 0.0f;
  float angle_increment = 0.0f;
  float range_min = 0.0f;
  float range_max = 0.0f;
  float scan_time = 0.0f;  // seconds between scans
  std::vector<float> ranges;
};

struct Odometry {  // nav_msgs/Odometry on /odom and the odom → base_link transform on /tf
  double stamp = 0.0;
  double x = 0.0, y = 0.0, theta = 0.0;
  double linear_velocity = 0.0;   // m/s along base_link's x
  double angular_velocity = 0.0;  // rad/s
};

struct Contents {
  std::vector<Scan> scans;              // stamp order
  std::vector<Odometry> odometry;       // stamp order
  std::array<double, 3> laser_mount{};  // base_link → laser (x, y, theta) on /tf_static
};

// True when dgmap was built with Debian's ROS 1 bag packages.
bool BagWritingAvailable();

// Writes the bag (LZ4-compressed chunks: a fifth of the size, and faster to write). Throws
// std::runtime_error naming the path when it cannot, or when built without ROS.
void WriteBagFile(const std::string& path, const Contents& contents);

}  // namespace dgmap::sim::bag
