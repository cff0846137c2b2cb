#include "io/odometry_interpolation.h"

#include <algorithm>
#include <cassert>

namespace dgmap::io {
namespace {

// The first sample strictly after the stamp; the one before it is at or before the stamp.
std::span<const OdometrySample>::iterator FirstAfter(std::span<const OdometrySample> samples,
                                                     double stamp) {
  assert(!samples.empty());
  return std::upper_bound(samples.begin(), samples.end(), stamp,
                          [](double t, const OdometrySample& sample) { return t < sample.stamp; });
}

}  // namespace

InterpolatedOdometry InterpolateOdometry(std::span<const OdometrySample> samples, double stamp) {
  const auto after = FirstAfter(samples, stamp);
  if (after == samples.begin()) return {samples.front().pose, true};
  const OdometrySample& before = *(after - 1);
  if (after == samples.end()) return {before.pose, stamp > before.stamp};
  const double t = (stamp - before.stamp) / (after->stamp - before.stamp);
  return {geometry::Interpolate(before.pose, after->pose, t), false};
}

InterpolatedOdometry OdometryAt(std::span<const OdometrySample> samples, double stamp,
                                OdometryAtScan mode) {
  if (mode == OdometryAtScan::kInterpolated) return InterpolateOdometry(samples, stamp);
  const auto after = FirstAfter(samples, stamp);
  if (after == samples.begin()) return {samples.front().pose, true};
  const OdometrySample& before = *(after - 1);
  return {before.pose, after == samples.end() && stamp > before.stamp};
}

}  // namespace dgmap::io
