#include "io/odometry_interpolation.h"

#include <algorithm>
#include <cassert>

namespace dgmap::io {

InterpolatedOdometry InterpolateOdometry(std::span<const OdometrySample> samples, double stamp) {
  assert(!samples.empty());
  // The first sample strictly after the stamp; the one before it is at or before the stamp.
  const auto after =
      std::upper_bound(samples.begin(), samples.end(), stamp,
                       [](double t, const OdometrySample& sample) { return t < sample.stamp; });
  if (after == samples.begin()) return {samples.front().pose, true};
  const OdometrySample& before = *(after - 1);
  if (after == samples.end()) return {before.pose, stamp > before.stamp};
  const double t = (stamp - before.stamp) / (after->stamp - before.stamp);
  return {geometry::Interpolate(before.pose, after->pose, t), false};
}

}  // namespace dgmap::io
