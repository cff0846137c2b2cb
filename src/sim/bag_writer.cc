// Built as C++17 (see bag_writer.h): the only file of dgmap_sim that sees ROS headers.

#include "sim/bag_writer.h"

#include <geometry_msgs/TransformStamped.h>
#include <nav_msgs/Odometry.h>
#include <ros/message_traits.h>
#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <sensor_msgs/LaserScan.h>
#include <tf2_msgs/TFMessage.h>

#include <algorithm>
#include <boost/make_shared.hpp>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <system_error>

namespace dgmap::sim::bag {
namespace {

constexpr const char* kOdomFrame = "odom";
constexpr const char* kBaseFrame = "base_link";
constexpr const char* kLaserFrame = "laser";

geometry_msgs::Quaternion Yaw(double theta) {
  geometry_msgs::Quaternion q;
  q.z = std::sin(0.5 * theta);
  q.w = std::cos(0.5 * theta);
  return q;
}

geometry_msgs::TransformStamped Transform(double stamp, const char* parent, const char* child,
                                          double x, double y, double theta) {
  geometry_msgs::TransformStamped transform;
  transform.header.stamp = ros::Time(stamp);
  transform.header.frame_id = parent;
  transform.child_frame_id = child;
  transform.transform.translation.x = x;
  transform.transform.translation.y = y;
  transform.transform.rotation = Yaw(theta);
  return transform;
}

sensor_msgs::LaserScan ScanMessage(const Scan& scan, std::uint32_t sequence) {
  sensor_msgs::LaserScan message;
  message.header.seq = sequence;
  message.header.stamp = ros::Time(scan.stamp);
  message.header.frame_id = kLaserFrame;
  message.angle_min = scan.angle_min;
  message.angle_increment = scan.angle_increment;
  message.angle_max =
      scan.angle_min + static_cast<float>(scan.ranges.size() - 1) * scan.angle_increment;
  message.scan_time = scan.scan_time;
  message.range_min = scan.range_min;
  message.range_max = scan.range_max;
  message.ranges = scan.ranges;
  return message;
}

nav_msgs::Odometry OdometryMessage(const Odometry& odometry, std::uint32_t sequence) {
  nav_msgs::Odometry message;
  message.header.seq = sequence;
  message.header.stamp = ros::Time(odometry.stamp);
  message.header.frame_id = kOdomFrame;
  message.child_frame_id = kBaseFrame;
  message.pose.pose.position.x = odometry.x;
  message.pose.pose.position.y = odometry.y;
  message.pose.pose.orientation = Yaw(odometry.theta);
  message.twist.twist.linear.x = odometry.linear_velocity;
  message.twist.twist.angular.z = odometry.angular_velocity;
  return message;
}

void Write(rosbag::Bag& bag, const Contents& contents) {
  // The static transform is latched, as a tf2 static_transform_publisher records it; a latched
  // connection needs its full header given explicitly.
  double first_stamp =
      contents.scans.empty() ? contents.odometry.front().stamp : contents.scans.front().stamp;
  if (!contents.odometry.empty())
    first_stamp = std::min(first_stamp, contents.odometry.front().stamp);
  tf2_msgs::TFMessage mount;
  mount.transforms.push_back(Transform(first_stamp, kBaseFrame, kLaserFrame,
                                       contents.laser_mount[0], contents.laser_mount[1],
                                       contents.laser_mount[2]));
  const auto latched = boost::make_shared<ros::M_string>();
  (*latched)["callerid"] = "/dgmap_simulate";
  (*latched)["latching"] = "1";
  (*latched)["type"] = ros::message_traits::datatype(mount);
  (*latched)["md5sum"] = ros::message_traits::md5sum(mount);
  (*latched)["message_definition"] = ros::message_traits::definition(mount);
  bag.write("/tf_static", ros::Time(first_stamp), mount, latched);

  // Odometry and scans interleaved by stamp, odometry first at equal stamps (a reader then has
  // the odometry at a scan's stamp when the scan arrives).
  std::size_t scan = 0;
  std::size_t odometry = 0;
  while (scan < contents.scans.size() || odometry < contents.odometry.size()) {
    const bool odometry_next = odometry < contents.odometry.size() &&
                               (scan == contents.scans.size() ||
                                contents.odometry[odometry].stamp <= contents.scans[scan].stamp);
    if (odometry_next) {
      const Odometry& sample = contents.odometry[odometry];
      const ros::Time stamp(sample.stamp);
      bag.write("/odom", stamp, OdometryMessage(sample, static_cast<std::uint32_t>(odometry)));
      tf2_msgs::TFMessage tf;
      tf.transforms.push_back(
          Transform(sample.stamp, kOdomFrame, kBaseFrame, sample.x, sample.y, sample.theta));
      bag.write("/tf", stamp, tf);
      ++odometry;
    } else {
      const Scan& sample = contents.scans[scan];
      bag.write("/scan", ros::Time(sample.stamp),
                ScanMessage(sample, static_cast<std::uint32_t>(scan)));
      ++scan;
    }
  }
}

}  // namespace

bool BagWritingAvailable() { return true; }

void WriteBagFile(const std::string& path, const Contents& contents) {
  if (contents.scans.empty() && contents.odometry.empty()) {
    throw std::runtime_error(path + ": nothing to write into a bag");
  }
  // Written under a temporary name and renamed, so a failure never leaves half a bag behind.
  const std::string temporary = path + ".partial";
  try {
    rosbag::Bag bag;
    bag.open(temporary, rosbag::bagmode::Write);
    bag.setCompression(rosbag::compression::LZ4);
    Write(bag, contents);
    bag.close();
  } catch (const rosbag::BagException& error) {
    std::error_code ignored;
    std::filesystem::remove(temporary, ignored);
    throw std::runtime_error(path + ": cannot write the bag: " + error.what());
  }
  std::error_code error;
  std::filesystem::rename(temporary, path, error);
  if (error)
    throw std::runtime_error(path + ": cannot rename " + temporary + ": " + error.message());
}

}  // namespace dgmap::sim::bag
