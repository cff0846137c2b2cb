#pragma once
// Drives a differential-drive robot along a polyline: pure pursuit with speed, turn-rate and
// acceleration limits, turning in place when the path bends back sharply.

#include <cstddef>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::sim {

struct ControllerOptions {
  double max_speed = 0.4;                 // m/s, the paper's Roombas
  double max_turn_rate = 0.5;             // rad/s, ditto
  double max_acceleration = 0.5;          // m/s²
  double max_angular_acceleration = 1.0;  // rad/s²
  double lookahead = 0.6;                 // m from the robot to the point it steers to
  // A steering point more than this far off the heading (rad) makes the robot stop and turn.
  double turn_in_place_angle = 1.0;
  double goal_tolerance = 0.05;  // m from the path's end at which the robot stops
};

struct Velocity {
  double linear = 0.0;   // m/s along the robot's x axis
  double angular = 0.0;  // rad/s
};

// The pose after moving with constant velocity for dt seconds, integrated exactly along the arc.
geometry::Pose2 Advance(const geometry::Pose2& pose, Velocity velocity, double dt);

// A polyline parametrised by arc length.
class Path {
 public:
  // At least two points; consecutive duplicates are dropped.
  explicit Path(std::vector<geometry::Point2> points);

  double length() const { return cumulative_.back(); }
  const std::vector<geometry::Point2>& points() const { return points_; }
  geometry::Point2 PointAt(double s) const;
  // The arc length of the point of the path nearest to p, among arc lengths in [from, to].
  double Project(geometry::Point2 p, double from, double to) const;
  // Standing on the first point, looking along the first segment.
  geometry::Pose2 StartPose() const;

 private:
  std::vector<geometry::Point2> points_;
  std::vector<double> cumulative_;  // arc length at each point
};

class PathFollower {
 public:
  PathFollower(Path path, const ControllerOptions& options);

  // The velocity to command next, from the robot's pose and current velocity; dt is the control
  // period (the command is already limited by the accelerations over dt).
  Velocity Update(const geometry::Pose2& pose, Velocity current, double dt);
  // The robot has reached the path's end (it may still be braking).
  bool arrived() const { return arrived_; }
  double progress() const { return progress_; }
  const Path& path() const { return path_; }

 private:
  Velocity Desired(const geometry::Pose2& pose);

  Path path_;
  ControllerOptions options_;
  double progress_ = 0.0;  // arc length of the robot's projection; never moves back
  bool arrived_ = false;
};

}  // namespace dgmap::sim
