#pragma once
// Wheel odometry of a miscalibrated differential-drive robot: systematic errors (distance and turn
// scale, a heading bias per metre from unequal wheels) plus random errors that grow with the
// motion. Integrated, it drifts without bound, as real odometry does.

#include <cstdint>
#include <string_view>

#include "geometry/pose.h"

namespace dgmap::sim {

struct OdometryOptions {
  // Systematic errors, the same on every step. Together they turn the office tour's odometry by
  // about 80° and make its relations error ~60× that of SLAM, while the error accumulated between
  // two SLAM updates (1 m) stays within what scan matching corrects.
  double translation_scale_error = 0.01;  // reports 1 % more distance than driven (tyre wear)
  double rotation_scale_error = 0.02;     // reports 2 % more turn than turned (wheelbase error)
  double heading_bias = 0.005;            // rad per metre driven (≈ 0.3°/m, unequal wheels)
  // Random errors as random walks: the variance grows linearly with the motion, so the drift does
  // not depend on the simulation step. Each is the σ after one unit of motion.
  double translation_noise = 0.01;         // m/√m along the direction of travel
  double lateral_noise = 0.005;            // m/√m sideways (wheel slip)
  double rotation_noise = 0.02;            // rad/√rad from turning
  double rotation_noise_per_metre = 0.01;  // rad/√m from driving
  double rate = 20.0;                      // odometry messages per second in the log
};

// "default": the values above. "heading-drift": an odometry whose heading goes far off, as on a
// robot with a mis-set gyro or slipping wheels: 0.4 rad (23°) of heading drift per metre driven,
// twice the turn scale error, more heading noise. Between two filter updates (1 m) its heading
// is then further off than the scan matcher's hill climbing pulls back, which a particle filter
// fed with it does not survive. Throws std::invalid_argument for any other name.
OdometryOptions OdometryPreset(std::string_view name);

class OdometryModel {
 public:
  OdometryModel(const OdometryOptions& options, std::uint64_t seed);

  const OdometryOptions& options() const { return options_; }

  // What the encoders report for the true motion `increment` (in the robot's frame at the start of
  // the step); `step` keys the noise, so the same step always gets the same error.
  geometry::Pose2 MeasureIncrement(const geometry::Pose2& increment, std::uint64_t step) const;

 private:
  OdometryOptions options_;
  std::uint64_t seed_;
};

}  // namespace dgmap::sim
