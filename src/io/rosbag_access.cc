// Compiled as C++17 (see rosbag_access.h).
#include "io/rosbag_access.h"

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <rosbag/view.h>
#include <sensor_msgs/LaserScan.h>
#include <tf2_msgs/TFMessage.h>

namespace dgmap::io::rosbag_access {
namespace {

Time FromRos(const ros::Time& time) { return {time.sec, time.nsec}; }

Quaternion FromRos(const geometry_msgs::Quaternion& q) { return {q.x, q.y, q.z, q.w}; }

template <typename Message>
boost::shared_ptr<Message> Instantiate(const rosbag::MessageInstance& instance) {
  boost::shared_ptr<Message> message = instance.instantiate<Message>();
  if (!message) {
    throw BagAccessError("topic '" + instance.getTopic() + "': message of type " +
                         instance.getDataType() + " (md5 " + instance.getMD5Sum() +
                         ") cannot be read as " + ros::message_traits::DataType<Message>::value());
  }
  return message;
}

// Runs `body`, turning rosbag's and the deserializer's exceptions into BagAccessError. A visitor's
// own exceptions are not rosbag's and pass through.
template <typename Body>
auto Guarded(Body body) {
  try {
    return body();
  } catch (const rosbag::BagException& error) {
    throw BagAccessError(std::string("not a readable ROS bag (truncated or corrupt?): ") +
                         error.what());
  } catch (const ros::Exception& error) {
    throw BagAccessError(std::string("cannot decode a message (corrupt bag?): ") + error.what());
  }
}

}  // namespace

struct BagFile::Impl {
  rosbag::Bag bag;
};

BagFile::BagFile(const std::string& path) : impl_(std::make_unique<Impl>()) {
  Guarded([&] { impl_->bag.open(path, rosbag::bagmode::Read); });
}

BagFile::~BagFile() = default;

std::vector<Connection> BagFile::Connections() const {
  return Guarded([&] {
    std::vector<Connection> connections;
    rosbag::View all(impl_->bag);
    for (const rosbag::ConnectionInfo* connection : all.getConnections()) {
      connections.push_back({connection->topic, connection->datatype});
    }
    return connections;
  });
}

std::size_t BagFile::MessageCount(const std::string& topic) const {
  return Guarded([&] {
    return static_cast<std::size_t>(rosbag::View(impl_->bag, rosbag::TopicQuery(topic)).size());
  });
}

void BagFile::Read(const std::vector<std::string>& topics, MessageVisitor& visitor) const {
  Guarded([&] {
    rosbag::View view(impl_->bag, rosbag::TopicQuery(topics));
    std::vector<TransformMessage> transforms;
    for (const rosbag::MessageInstance& instance : view) {
      const std::string& type = instance.getDataType();
      if (type == "sensor_msgs/LaserScan") {
        const auto message = Instantiate<sensor_msgs::LaserScan>(instance);
        ScanMessage scan;
        scan.stamp = FromRos(message->header.stamp);
        scan.frame_id = message->header.frame_id;
        scan.angle_min = message->angle_min;
        scan.angle_increment = message->angle_increment;
        scan.range_min = message->range_min;
        scan.range_max = message->range_max;
        scan.ranges = message->ranges;
        visitor.OnScan(instance.getTopic(), scan);
      } else if (type == "nav_msgs/Odometry") {
        const auto message = Instantiate<nav_msgs::Odometry>(instance);
        OdometryMessage odometry;
        odometry.stamp = FromRos(message->header.stamp);
        odometry.frame_id = message->header.frame_id;
        odometry.child_frame_id = message->child_frame_id;
        const auto& position = message->pose.pose.position;
        odometry.position = {position.x, position.y, position.z};
        odometry.orientation = FromRos(message->pose.pose.orientation);
        visitor.OnOdometry(instance.getTopic(), odometry);
      } else if (type == "tf2_msgs/TFMessage" || type == "tf/tfMessage") {
        // tf/tfMessage has the same definition and md5 as tf2_msgs/TFMessage.
        const auto message = Instantiate<tf2_msgs::TFMessage>(instance);
        transforms.clear();
        for (const geometry_msgs::TransformStamped& stamped : message->transforms) {
          TransformMessage transform;
          transform.stamp = FromRos(stamped.header.stamp);
          transform.frame_id = stamped.header.frame_id;
          transform.child_frame_id = stamped.child_frame_id;
          const auto& translation = stamped.transform.translation;
          transform.translation = {translation.x, translation.y, translation.z};
          transform.rotation = FromRos(stamped.transform.rotation);
          transforms.push_back(std::move(transform));
        }
        visitor.OnTransforms(instance.getTopic(), transforms);
      }
    }
  });
}

}  // namespace dgmap::io::rosbag_access
