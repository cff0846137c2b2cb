#pragma once
// Test helper: writes small ROS 1 bags with rosbag_storage, so that io_test can check the bag
// reader on cases the benchmark bags lack (mount chains, upside-down lasers, lz4, /tf odometry).
// Compiled as C++17 like rosbag_access.cc, for the same reason.

#include <memory>
#include <string>
#include <vector>

#include "io/rosbag_access.h"

namespace dgmap::io::rosbag_access {

class TestBagWriter {
 public:
  enum class Compression { kNone, kBz2, kLz4 };
  TestBagWriter(const std::string& path, Compression compression);
  ~TestBagWriter();
  TestBagWriter(const TestBagWriter&) = delete;
  TestBagWriter& operator=(const TestBagWriter&) = delete;

  // Each message is recorded at its header stamp.
  void Write(const std::string& topic, const ScanMessage& message);
  void Write(const std::string& topic, const OdometryMessage& message);
  void Write(const std::string& topic, const std::vector<TransformMessage>& transforms);
  void Close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dgmap::io::rosbag_access
