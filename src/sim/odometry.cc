#include "sim/odometry.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/random.h"

namespace dgmap::sim {

OdometryOptions OdometryPreset(std::string_view name) {
  OdometryOptions options;
  if (name == "default") return options;
  if (name == "heading-drift") {
    options.rotation_scale_error = 0.04;
    options.heading_bias = 0.4;
    options.rotation_noise = 0.05;
    options.rotation_noise_per_metre = 0.03;
    return options;
  }
  throw std::invalid_argument("unknown odometry '" + std::string(name) +
                              "' (known: default, heading-drift)");
}

OdometryModel::OdometryModel(const OdometryOptions& options, std::uint64_t seed)
    : options_(options), seed_(seed) {
  if (!(options.rate > 0.0)) throw std::invalid_argument("odometry rate must be positive");
  for (const double sigma : {options.translation_noise, options.lateral_noise,
                             options.rotation_noise, options.rotation_noise_per_metre}) {
    if (!(sigma >= 0.0)) throw std::invalid_argument("odometry noise must not be negative");
  }
}

geometry::Pose2 OdometryModel::MeasureIncrement(const geometry::Pose2& increment,
                                                std::uint64_t step) const {
  const double distance = std::hypot(increment.x, increment.y);
  const double turn = std::abs(increment.theta);
  const auto noise = [&](std::uint64_t component, double variance) {
    return std::sqrt(variance) * StandardNormal(seed_, RandomStream::kOdometry, step, component);
  };
  const OdometryOptions& o = options_;
  const double scale = 1.0 + o.translation_scale_error;
  return {
      scale * increment.x + noise(0, o.translation_noise * o.translation_noise * distance),
      scale * increment.y + noise(1, o.lateral_noise * o.lateral_noise * distance),
      (1.0 + o.rotation_scale_error) * increment.theta + o.heading_bias * increment.x +
          noise(2, o.rotation_noise * o.rotation_noise * turn +
                       o.rotation_noise_per_metre * o.rotation_noise_per_metre * distance),
  };
}

}  // namespace dgmap::sim
