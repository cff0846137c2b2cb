#pragma once
// GMapping's odometry motion model: Gaussian noise on the odometry increment with standard
// deviations linear in the increment.

#include <algorithm>
#include <array>
#include <cmath>

#include "geometry/pose.h"
#include "matching/pose_gaussian.h"

namespace dgmap::filter {

struct MotionModelOptions {
  // Names as in GMapping's code and slam_gmapping's parameters. Careful: in the code `srt` scales
  // translation into rotation noise and `str` rotation into translation noise; the ROS wiki
  // describes these two the other way round. We follow the code, so existing YAML files behave
  // as they did with slam_gmapping.
  double srr = 0.1;  // translation noise per metre of translation
  double srt = 0.2;  // rotation noise (rad) per metre of translation
  double str = 0.1;  // translation noise (m) per radian of rotation
  double stt = 0.2;  // rotation noise per radian of rotation

  friend bool operator==(const MotionModelOptions&, const MotionModelOptions&) = default;
};

// Standard deviations (x, y, theta) for the increment `delta`, expressed in the previous odometry
// frame.
inline std::array<double, 3> MotionSigmas(const geometry::Pose2& delta, const MotionModelOptions& o) {
  const double ax = std::abs(delta.x), ay = std::abs(delta.y), at = std::abs(delta.theta);
  return {o.srr * ax + o.str * at + 0.3 * o.srr * ay, o.srr * ay + o.str * at + 0.3 * o.srr * ax,
          o.stt * at + o.srt * std::sqrt(delta.x * delta.x + delta.y * delta.y)};
}

// Moves `pose` by the odometry increment from `odometry_before` to `odometry_now`, perturbed by
// the standard-normal draws `z` scaled by MotionSigmas.
inline geometry::Pose2 SampleMotion(const geometry::Pose2& pose, const geometry::Pose2& odometry_before,
                                    const geometry::Pose2& odometry_now, const MotionModelOptions& options,
                                    const std::array<double, 3>& z) {
  const geometry::Pose2 delta = geometry::Relative(odometry_before, odometry_now);
  const std::array<double, 3> sigma = MotionSigmas(delta, options);
  const geometry::Pose2 noisy{delta.x + sigma[0] * z[0], delta.y + sigma[1] * z[1],
                              delta.theta + sigma[2] * z[2]};
  return geometry::Compose(pose, noisy);
}

// The lower-triangular L with L Lᵀ = covariance (a zero row where the covariance is singular).
inline matching::Matrix3 CholeskyFactor(const matching::Matrix3& covariance) {
  matching::Matrix3 l{};
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b <= a; ++b) {
      double sum = covariance[a][b];
      for (int k = 0; k < b; ++k) sum -= l[a][k] * l[b][k];
      if (a == b) {
        l[a][b] = std::sqrt(std::max(sum, 0.0));
      } else {
        l[a][b] = l[b][b] > 0.0 ? sum / l[b][b] : 0.0;
      }
    }
  }
  return l;
}

// As above with correlated noise: the increment perturbed by factor · z, `factor` the Cholesky
// factor of the increment's covariance in the previous odometry frame.
inline geometry::Pose2 SampleCorrelatedMotion(const geometry::Pose2& pose,
                                              const geometry::Pose2& odometry_before,
                                              const geometry::Pose2& odometry_now,
                                              const matching::Matrix3& factor,
                                              const std::array<double, 3>& z) {
  const geometry::Pose2 delta = geometry::Relative(odometry_before, odometry_now);
  double noise[3] = {0.0, 0.0, 0.0};
  for (int a = 0; a < 3; ++a)
    for (int k = 0; k <= a; ++k) noise[a] += factor[a][k] * z[static_cast<std::size_t>(k)];
  return geometry::Compose(pose, {delta.x + noise[0], delta.y + noise[1], delta.theta + noise[2]});
}

}  // namespace dgmap::filter
