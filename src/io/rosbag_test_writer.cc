// Compiled as C++17 (see rosbag_access.h).
#include "io/rosbag_test_writer.h"

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <sensor_msgs/LaserScan.h>
#include <tf2_msgs/TFMessage.h>

namespace dgmap::io::rosbag_access {
namespace {

ros::Time ToRos(const Time& time) { return ros::Time(time.sec, time.nsec); }

geometry_msgs::Quaternion ToRos(const Quaternion& q) {
  geometry_msgs::Quaternion result;
  result.x = q.x;
  result.y = q.y;
  result.z = q.z;
  result.w = q.w;
  return result;
}

}  // namespace

struct TestBagWriter::Impl {
  rosbag::Bag bag;
};

TestBagWriter::TestBagWriter(const std::string& path, Compression compression)
    : impl_(std::make_unique<Impl>()) {
  impl_->bag.open(path, rosbag::bagmode::Write);
  impl_->bag.setCompression(compression == Compression::kLz4   ? rosbag::compression::LZ4
                            : compression == Compression::kBz2 ? rosbag::compression::BZ2
                                                               : rosbag::compression::Uncompressed);
}

TestBagWriter::~TestBagWriter() = default;

void TestBagWriter::Write(const std::string& topic, const ScanMessage& message) {
  sensor_msgs::LaserScan scan;
  scan.header.stamp = ToRos(message.stamp);
  scan.header.frame_id = message.frame_id;
  scan.angle_min = message.angle_min;
  scan.angle_increment = message.angle_increment;
  scan.angle_max =
      message.angle_min + message.angle_increment * static_cast<float>(message.ranges.size() - 1);
  scan.range_min = message.range_min;
  scan.range_max = message.range_max;
  scan.ranges = message.ranges;
  impl_->bag.write(topic, scan.header.stamp, scan);
}

void TestBagWriter::Write(const std::string& topic, const OdometryMessage& message) {
  nav_msgs::Odometry odometry;
  odometry.header.stamp = ToRos(message.stamp);
  odometry.header.frame_id = message.frame_id;
  odometry.child_frame_id = message.child_frame_id;
  odometry.pose.pose.position.x = message.position[0];
  odometry.pose.pose.position.y = message.position[1];
  odometry.pose.pose.position.z = message.position[2];
  odometry.pose.pose.orientation = ToRos(message.orientation);
  impl_->bag.write(topic, odometry.header.stamp, odometry);
}

void TestBagWriter::Write(const std::string& topic,
                          const std::vector<TransformMessage>& transforms) {
  tf2_msgs::TFMessage message;
  for (const TransformMessage& transform : transforms) {
    geometry_msgs::TransformStamped stamped;
    stamped.header.stamp = ToRos(transform.stamp);
    stamped.header.frame_id = transform.frame_id;
    stamped.child_frame_id = transform.child_frame_id;
    stamped.transform.translation.x = transform.translation[0];
    stamped.transform.translation.y = transform.translation[1];
    stamped.transform.translation.z = transform.translation[2];
    stamped.transform.rotation = ToRos(transform.rotation);
    message.transforms.push_back(stamped);
  }
  const ros::Time stamp = transforms.empty() ? ros::Time(1, 0) : ToRos(transforms.front().stamp);
  impl_->bag.write(topic, stamp, message);
}

void TestBagWriter::Close() { impl_->bag.close(); }

}  // namespace dgmap::io::rosbag_access
