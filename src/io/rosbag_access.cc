// Compiled as C++17 (see rosbag_access.h).
#include "io/rosbag_access.h"

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <rosbag/view.h>
#include <sensor_msgs/LaserScan.h>
#include <tf2_msgs/TFMessage.h>

#include <cstdint>
#include <cstring>
#include <vector>

namespace dgmap::io::rosbag_access {
namespace {

Time FromRos(const ros::Time& time) { return {time.sec, time.nsec}; }

Quaternion FromRos(const geometry_msgs::Quaternion& q) { return {q.x, q.y, q.z, q.w}; }

// Walks a message's serialized bytes far enough to check its variable-length fields: ROS's
// deserializer resizes a string or array to the length the bytes declare before it checks that
// they hold that much, so a damaged length of 2^30 makes it allocate and clear gigabytes.
class SerializedCheck {
 public:
  SerializedCheck(const std::vector<std::uint8_t>& bytes, const rosbag::MessageInstance& instance)
      : bytes_(bytes), instance_(instance) {}

  void Skip(std::size_t count) {
    if (count > bytes_.size() - offset_) Fail("is cut off");
    offset_ += count;
  }
  std::uint32_t Length() {
    Skip(4);
    std::uint32_t length;
    std::memcpy(&length, bytes_.data() + offset_ - 4, 4);
    return length;
  }
  // A string, or an array of `element` bytes per element.
  void Variable(std::size_t element) {
    const std::uint32_t length = Length();
    if (length > (bytes_.size() - offset_) / element)
      Fail("declares " + std::to_string(length) + " elements of a field in " +
           std::to_string(bytes_.size() - offset_) + " bytes");
    offset_ += length * element;
  }
  void Header() {
    Skip(12);     // seq, stamp
    Variable(1);  // frame_id
  }

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    throw BagAccessError("topic '" + instance_.getTopic() + "': a " + instance_.getDataType() +
                         " message at " + std::to_string(instance_.getTime().toSec()) + " s " +
                         what + " (corrupt bag?)");
  }
  const std::vector<std::uint8_t>& bytes_;
  const rosbag::MessageInstance& instance_;
  std::size_t offset_ = 0;
};

void CheckSerialized(const sensor_msgs::LaserScan*, SerializedCheck& check) {
  check.Header();
  check.Skip(7 * 4);  // angle_min … range_max
  check.Variable(4);  // ranges
  check.Variable(4);  // intensities
}
void CheckSerialized(const nav_msgs::Odometry*, SerializedCheck& check) {
  check.Header();
  check.Variable(1);  // child_frame_id; the rest is fixed-size and checked by the deserializer
}
void CheckSerialized(const tf2_msgs::TFMessage*, SerializedCheck& check) {
  const std::uint32_t count = check.Length();
  for (std::uint32_t i = 0; i < count; ++i) {
    check.Header();
    check.Variable(1);  // child_frame_id
    check.Skip(7 * 8);  // translation, rotation
  }
}

// The message, deserialized from its bytes once their lengths are checked.
template <typename Message>
boost::shared_ptr<Message> Instantiate(const rosbag::MessageInstance& instance) {
  if (!instance.isType<Message>()) {
    throw BagAccessError("topic '" + instance.getTopic() + "': message of type " +
                         instance.getDataType() + " (md5 " + instance.getMD5Sum() +
                         ") cannot be read as " + ros::message_traits::DataType<Message>::value());
  }
  std::vector<std::uint8_t> bytes(instance.size());
  ros::serialization::OStream out(bytes.data(), static_cast<std::uint32_t>(bytes.size()));
  instance.write(out);
  SerializedCheck check(bytes, instance);
  CheckSerialized(static_cast<const Message*>(nullptr), check);
  auto message = boost::make_shared<Message>();
  ros::serialization::IStream in(bytes.data(), static_cast<std::uint32_t>(bytes.size()));
  ros::serialization::deserialize(in, *message);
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
