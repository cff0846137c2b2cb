#pragma once
// A planar laser scanner: exact ray casting against the world, then the sensor's imperfections
// (Gaussian range noise, rounding to the device's resolution, missing returns, maximum range).

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "geometry/laser_scan.h"
#include "geometry/pose.h"
#include "sim/world.h"

namespace dgmap::sim {

// Defaults are the SICK LMS200 as CARMEN logs record it (see LaserPreset for the others).
struct LaserOptions {
  std::string model = "lms200";
  double angle_min = -1.5707963267948966;         // −90°: beam 0 points to the robot's right
  double angle_increment = 0.017453292519943295;  // 1°
  int beams = 181;
  double range_min = 0.0;
  // Readings at or beyond, and missing returns, report exactly this ("no return").
  double range_max = 80.0;
  double range_noise = 0.01;        // σ of the Gaussian range noise, metres
  double range_resolution = 0.01;   // readings are rounded to this, metres (0: not rounded)
  double miss_probability = 0.005;  // chance that a beam returns nothing
  double rate = 5.0;                // scans per second
  geometry::Pose2 mount;            // the laser in the robot's base frame
};

// "lms200" (180°, 181 beams, 80 m, 5 Hz), "lms360" (0.5° steps, 360 beams centred, 80 m, 5 Hz),
// "urg04lx" (240°, 682 beams, 4 m, 10 Hz). Throws
// std::invalid_argument for any other name.
LaserOptions LaserPreset(std::string_view name);
// A laser with `beams` beams spread evenly over `field_of_view` radians, both ends included
// (a full circle does not repeat its first beam), centred on the laser's x axis.
LaserOptions CustomLaser(double field_of_view, int beams, double range_max);

class LaserModel {
 public:
  LaserModel(const LaserOptions& options, std::uint64_t seed);

  const LaserOptions& options() const { return options_; }

  // The scan the laser on a robot at `robot` (world frame) records; scan_index keys its noise.
  geometry::LaserScan Measure(const World& world, const geometry::Pose2& robot, double stamp,
                              std::uint64_t scan_index) const;

 private:
  LaserOptions options_;
  std::uint64_t seed_;
  std::vector<geometry::Point2> beam_directions_;  // unit vectors in the laser frame
};

}  // namespace dgmap::sim
