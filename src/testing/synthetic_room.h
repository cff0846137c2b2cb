#pragma once
// Test support: a small room of line segments and an exact ray caster, for unit tests of the
// matcher, the filter and the back ends (the simulator in src/sim is the full-size version).

#include <cmath>
#include <numbers>
#include <vector>

#include "geometry/laser_scan.h"
#include "geometry/pose.h"

namespace dgmap::testing {

struct Segment {
  geometry::Point2 a, b;
};

// A 10 × 8 m room with two boxes: enough structure to pin x, y and theta.
inline std::vector<Segment> Room() {
  std::vector<Segment> walls = {{{-5, -4}, {5, -4}}, {{5, -4}, {5, 4}}, {{5, 4}, {-5, 4}}, {{-5, 4}, {-5, -4}}};
  auto box = [&](double x0, double y0, double x1, double y1) {
    walls.push_back({{x0, y0}, {x1, y0}});
    walls.push_back({{x1, y0}, {x1, y1}});
    walls.push_back({{x1, y1}, {x0, y1}});
    walls.push_back({{x0, y1}, {x0, y0}});
  };
  box(1.0, 1.0, 2.0, 1.6);
  box(-3.0, -2.5, -2.2, -1.0);
  box(3.0, -3.0, 3.4, -1.2);
  return walls;
}

inline double CastRay(const std::vector<Segment>& walls, geometry::Point2 origin, double angle, double max_range) {
  const geometry::Point2 d{std::cos(angle), std::sin(angle)};
  double best = max_range;
  for (const Segment& s : walls) {
    const geometry::Point2 e = s.b - s.a;
    const double denominator = d.x * e.y - d.y * e.x;
    if (std::abs(denominator) < 1e-12) continue;
    const geometry::Point2 w = s.a - origin;
    const double t = (w.x * e.y - w.y * e.x) / denominator;
    const double u = (w.x * d.y - w.y * d.x) / denominator;
    if (t > 0 && u >= 0 && u <= 1) best = std::min(best, t);
  }
  return best;
}

// A noise-free 180° scan from `pose` (a laser at the robot's centre).
inline geometry::LaserScan SimulateScan(const std::vector<Segment>& walls, const geometry::Pose2& pose,
                                        int beams = 361, double stamp = 0.0) {
  geometry::LaserScan scan;
  scan.stamp = stamp;
  scan.angle_min = -std::numbers::pi / 2;
  scan.angle_increment = std::numbers::pi / (beams - 1);
  scan.range_max = 30.0;
  for (int i = 0; i < beams; ++i)
    scan.ranges.push_back(
        static_cast<float>(CastRay(walls, pose.translation(), pose.theta + scan.beam_angle(i), 30.0)));
  return scan;
}

// A drive around the room: frames every ~0.1 m with odometry that drifts by a scale error.
inline std::vector<geometry::SensorFrame> RoomTour(int frames = 200, double odometry_scale = 1.03) {
  const auto walls = Room();
  std::vector<geometry::SensorFrame> tour;
  geometry::Pose2 truth{-1.0, -0.5, 0.0}, odometry = truth;
  for (int i = 0; i < frames; ++i) {
    const geometry::Pose2 step{0.1, 0.0, 2.0 * std::numbers::pi / 60.0};
    const geometry::Pose2 next = geometry::Compose(truth, step);
    if (i > 0) {
      const geometry::Pose2 delta = geometry::Relative(truth, next);
      odometry = geometry::Compose(odometry, {delta.x * odometry_scale, delta.y, delta.theta * odometry_scale});
      truth = next;
    }
    tour.push_back({SimulateScan(walls, truth, 181, 0.1 * i), odometry});
  }
  return tour;
}

}  // namespace dgmap::testing
