#pragma once
// The parts of ROS 1 bags the bag reader uses, as plain structs. ROS 1's generated message headers
// do not compile as C++20 (they use std::allocator<void>::rebind, removed in C++20), so the one
// file that includes them, rosbag_access.cc, is compiled as C++17 in its own target, and this
// header, which must stay C++17, is all that the rest of dgmap sees of ROS.

#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace dgmap::io::rosbag_access {

// Anything wrong with the bag file itself (cut, corrupt, unreadable), with rosbag's explanation.
class BagAccessError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Time {
  std::uint32_t sec = 0;
  std::uint32_t nsec = 0;
};

struct Quaternion {
  double x = 0.0, y = 0.0, z = 0.0, w = 1.0;
};

struct ScanMessage {  // sensor_msgs/LaserScan
  Time stamp;
  std::string frame_id;
  float angle_min = 0.0f;
  float angle_increment = 0.0f;
  float range_min = 0.0f;
  float range_max = 0.0f;
  std::vector<float> ranges;
};

struct OdometryMessage {  // nav_msgs/Odometry, the pose part
  Time stamp;
  std::string frame_id;
  std::string child_frame_id;
  std::array<double, 3> position{};
  Quaternion orientation;
};

struct TransformMessage {  // one geometry_msgs/TransformStamped of a tf2_msgs/TFMessage
  Time stamp;
  std::string frame_id;
  std::string child_frame_id;
  std::array<double, 3> translation{};
  Quaternion rotation;
};

struct Connection {
  std::string topic;
  std::string datatype;
};

// Receives the messages of a Read(), in bag order.
class MessageVisitor {
 public:
  virtual ~MessageVisitor() = default;
  virtual void OnScan(const std::string& topic, const ScanMessage& message) = 0;
  virtual void OnOdometry(const std::string& topic, const OdometryMessage& message) = 0;
  virtual void OnTransforms(const std::string& topic,
                            const std::vector<TransformMessage>& transforms) = 0;
};

// An open bag. All members throw BagAccessError for a damaged file; exceptions a visitor throws
// pass through unchanged.
class BagFile {
 public:
  explicit BagFile(const std::string& path);
  ~BagFile();
  BagFile(const BagFile&) = delete;
  BagFile& operator=(const BagFile&) = delete;

  std::vector<Connection> Connections() const;
  // From the bag's index, without reading the messages.
  std::size_t MessageCount(const std::string& topic) const;
  // Every message on `topics` of a type the visitor has a method for (LaserScan, Odometry,
  // TFMessage or tf/tfMessage), in one pass over the chunks. Messages of other types are skipped.
  void Read(const std::vector<std::string>& topics, MessageVisitor& visitor) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dgmap::io::rosbag_access
