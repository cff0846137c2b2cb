#pragma once
// What the readers produce and the writers consume: a log as scans with the odometry at each scan's
// stamp, plus the raw odometry stream.

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "geometry/laser_scan.h"
#include "geometry/pose.h"

namespace dgmap::io {

struct OdometrySample {
  double stamp = 0.0;
  geometry::Pose2 pose;  // odom → base_link
};

struct StampedPose {
  double stamp = 0.0;
  geometry::Pose2 pose;
};

struct Log {
  std::string source;                         // file the log came from
  std::vector<geometry::SensorFrame> frames;  // in stamp order
  std::vector<OdometrySample> odometry;       // the raw odometry stream, in stamp order
  // The robot pose each scan line carried, when the format has one (CARMEN FLASER/ROBOTLASER1
  // "x y theta" slot). Either empty or one per frame.
  std::vector<geometry::Pose2> logged_poses;
};

// Thrown for every malformed input, with a message naming file, line or message, and field.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace dgmap::io
