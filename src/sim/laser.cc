#include "sim/laser.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "sim/random.h"

namespace dgmap::sim {

LaserOptions LaserPreset(std::string_view name) {
  if (name == "lms200") return LaserOptions{};
  if (name == "urg04lx") {
    // Hokuyo URG-04LX, the paper's laser: 1024 steps per turn, 682 of them used (239.4°), 4 m,
    // ±1 cm up to 1 m and ±1 % beyond, millimetre output, 10 scans per second.
    LaserOptions urg;
    urg.model = "urg04lx";
    urg.angle_increment = 2.0 * std::numbers::pi / 1024.0;
    urg.beams = 682;
    urg.angle_min = -0.5 * (urg.beams - 1) * urg.angle_increment;
    urg.range_min = 0.02;
    urg.range_max = 4.0;
    urg.range_noise = 0.01;
    urg.range_resolution = 0.001;
    urg.miss_probability = 0.01;
    urg.rate = 10.0;
    return urg;
  }
  if (name == "lms360") {
    // A SICK LMS at 0.5° as a converted CARMEN log holds it: 361 readings over 180° with the
    // last one dropped, so 360 beams centred (−89.75° … +89.75°), 80 m, 5 scans per second.
    LaserOptions lms;
    lms.model = "lms360";
    lms.beams = 360;
    lms.angle_increment = std::numbers::pi / 360.0;
    lms.angle_min = -0.5 * (lms.beams - 1) * lms.angle_increment;
    return lms;
  }
  throw std::invalid_argument("unknown laser '" + std::string(name) +
                              "' (known: lms200, lms360, urg04lx, custom)");
}

LaserOptions CustomLaser(double field_of_view, int beams, double range_max) {
  if (!(field_of_view > 0.0 && field_of_view <= 2.0 * std::numbers::pi + 1e-9)) {
    throw std::invalid_argument("laser field of view must be in (0°, 360°]");
  }
  if (beams < 2) throw std::invalid_argument("a laser needs at least 2 beams");
  if (!(range_max > 0.0)) throw std::invalid_argument("laser max range must be positive");
  LaserOptions custom;
  custom.model = "custom";
  const bool full_circle = field_of_view >= 2.0 * std::numbers::pi - 1e-9;
  custom.angle_increment = field_of_view / (full_circle ? beams : beams - 1);
  custom.beams = beams;
  custom.angle_min = -0.5 * (beams - 1) * custom.angle_increment;
  custom.range_max = range_max;
  return custom;
}

LaserModel::LaserModel(const LaserOptions& options, std::uint64_t seed)
    : options_(options), seed_(seed) {
  if (options.beams < 1) throw std::invalid_argument("a laser needs at least one beam");
  if (!(options.range_max > 0.0)) throw std::invalid_argument("laser max range must be positive");
  if (!(options.rate > 0.0)) throw std::invalid_argument("laser rate must be positive");
  // Directions are computed once: a scan then costs one rotation per beam, no trigonometry.
  beam_directions_.reserve(static_cast<std::size_t>(options.beams));
  for (int i = 0; i < options.beams; ++i) {
    const double angle = options.angle_min + i * options.angle_increment;
    beam_directions_.push_back({std::cos(angle), std::sin(angle)});
  }
}

geometry::LaserScan LaserModel::Measure(const World& world, const geometry::Pose2& robot,
                                        double stamp, std::uint64_t scan_index) const {
  geometry::LaserScan scan;
  scan.stamp = stamp;
  scan.angle_min = options_.angle_min;
  scan.angle_increment = options_.angle_increment;
  scan.range_min = options_.range_min;
  scan.range_max = options_.range_max;
  scan.mount = options_.mount;
  scan.ranges.resize(beam_directions_.size());

  const geometry::Pose2 laser = geometry::Compose(robot, options_.mount);
  const double c = std::cos(laser.theta);
  const double s = std::sin(laser.theta);
  const auto no_return = static_cast<float>(options_.range_max);
  for (std::size_t i = 0; i < beam_directions_.size(); ++i) {
    const geometry::Point2 local = beam_directions_[i];
    const geometry::Point2 direction{c * local.x - s * local.y, s * local.x + c * local.y};
    const auto hit = world.CastRay(laser.translation(), direction, options_.range_max);
    if (!hit ||
        UniformOpen(seed_, RandomStream::kLaserMiss, scan_index, i) < options_.miss_probability) {
      scan.ranges[i] = no_return;
      continue;
    }
    double range = *hit + options_.range_noise *
                              StandardNormal(seed_, RandomStream::kLaserRange, scan_index, i);
    if (options_.range_resolution > 0.0) {
      range = std::round(range / options_.range_resolution) * options_.range_resolution;
    }
    range = std::max(range, 0.0);
    scan.ranges[i] = range >= options_.range_max ? no_return : static_cast<float>(range);
  }
  return scan;
}

}  // namespace dgmap::sim
