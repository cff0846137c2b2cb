#pragma once
// The odometry pose at an arbitrary stamp, from a stream of stamped odometry samples.

#include <span>

#include "geometry/pose.h"
#include "io/log.h"

namespace dgmap::io {

struct InterpolatedOdometry {
  geometry::Pose2 pose;
  bool clamped = false;  // the stamp lies outside the stream: the nearest sample was used
};

// Linear between the two samples bracketing `stamp` (angle along the shorter arc), the nearest
// sample before the first or after the last. `samples` must be non-empty and sorted by stamp.
InterpolatedOdometry InterpolateOdometry(std::span<const OdometrySample> samples, double stamp);

}  // namespace dgmap::io
