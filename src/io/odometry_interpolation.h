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

// Which odometry a scan gets from the odometry stream.
enum class OdometryAtScan {
  // Linear between the samples bracketing the scan's stamp, as slam_gmapping's tf lookup does.
  kInterpolated,
  // The last sample at or before the stamp. For logs whose stamps are arrival times that come in
  // bursts (Intel's: four odometry messages and two scans within 2 ms, then nothing for 100 ms),
  // where interpolating inside a burst mixes samples measured 100 ms apart.
  kPrevious,
};

// The odometry at `stamp` by `mode`; clamped as InterpolateOdometry outside the stream.
InterpolatedOdometry OdometryAt(std::span<const OdometrySample> samples, double stamp,
                                OdometryAtScan mode);

}  // namespace dgmap::io
