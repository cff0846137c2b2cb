#pragma once
// One planar laser scan in the robot's base frame, with any number of beams and any angular layout.

#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::geometry {

// No laser on a robot doing 2D SLAM measures farther (long-range 2D scanners reach 80–300 m): a
// longer reading is corrupt data whatever range_max the log declares, and is taken as no return.
// Without this bound one such reading, kilometres out, would stretch the map to match.
inline constexpr float kMaxPlausibleRange = 1000.0f;

struct LaserScan {
  double stamp = 0.0;            // seconds (the log's clock)
  double angle_min = 0.0;        // angle of beam 0 in the laser frame, radians
  double angle_increment = 0.0;  // may be negative (a clockwise scanner)
  double range_min = 0.0;        // readings below are invalid
  double range_max = 0.0;        // readings at or above are invalid ("no return")
  std::vector<float> ranges;
  // The laser in the robot's base frame. An upside-down laser is expressed by MirrorUpsideDown().
  Pose2 mount;

  std::size_t beam_count() const { return ranges.size(); }
  double beam_angle(std::size_t i) const { return angle_min + static_cast<double>(i) * angle_increment; }

  // A reading is valid when it is finite, > 0, ≥ range_min, < range_max and plausible.
  bool is_valid(std::size_t i) const {
    const float r = ranges[i];
    return std::isfinite(r) && r > 0.0f && r >= range_min && r < range_max &&
           r <= kMaxPlausibleRange;
  }
  // Readings that would be valid but for kMaxPlausibleRange.
  std::size_t implausible_count() const {
    std::size_t count = 0;
    for (const float r : ranges)
      count += r > kMaxPlausibleRange && r < range_max && std::isfinite(r) ? 1 : 0;
    return count;
  }
};

// A laser mounted upside down (rolled by pi about its x axis) sees its beams mirrored: beam angle a in
// its own frame is -a in the unrolled frame. Rewrites the layout so that the scan reads as a normal one.
inline void MirrorUpsideDown(LaserScan& scan) {
  scan.angle_min = -scan.angle_min;
  scan.angle_increment = -scan.angle_increment;
}

// A laser scan together with the robot's odometry pose at the scan's stamp: what the filter consumes.
struct SensorFrame {
  LaserScan scan;
  Pose2 odometry;  // odom → base_link at scan.stamp
};

}  // namespace dgmap::geometry
