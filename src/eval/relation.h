#pragma once
// A ground-truth relation of the Kümmerle et al. benchmark: how the robot moved between two stamps.

#include "geometry/pose.h"

namespace dgmap::eval {

struct Relation {
  double stamp1 = 0.0;  // seconds, the clock of the log (Unix or log-relative)
  double stamp2 = 0.0;
  // The robot's pose at stamp2 expressed in its frame at stamp1 (x, y in metres, theta in radians).
  geometry::Pose2 motion;
};

}  // namespace dgmap::eval
