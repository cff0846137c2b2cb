#include "sim/controller.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace dgmap::sim {

using geometry::Point2;
using geometry::Pose2;

Pose2 Advance(const Pose2& pose, Velocity velocity, double dt) {
  const double turn = velocity.angular * dt;
  if (std::abs(turn) < 1e-12) {
    return {pose.x + velocity.linear * dt * std::cos(pose.theta),
            pose.y + velocity.linear * dt * std::sin(pose.theta), pose.theta};
  }
  const double radius = velocity.linear / velocity.angular;
  return {pose.x + radius * (std::sin(pose.theta + turn) - std::sin(pose.theta)),
          pose.y - radius * (std::cos(pose.theta + turn) - std::cos(pose.theta)),
          geometry::NormalizeAngle(pose.theta + turn)};
}

Path::Path(std::vector<Point2> points) {
  for (const Point2 p : points) {
    if (points_.empty() || geometry::SquaredNorm(p - points_.back()) > 1e-12) points_.push_back(p);
  }
  if (points_.size() < 2) throw std::invalid_argument("a path needs at least two distinct points");
  cumulative_.push_back(0.0);
  for (std::size_t i = 1; i < points_.size(); ++i) {
    cumulative_.push_back(cumulative_.back() +
                          std::sqrt(geometry::SquaredNorm(points_[i] - points_[i - 1])));
  }
}

Point2 Path::PointAt(double s) const {
  s = std::clamp(s, 0.0, length());
  // The segment [i, i+1] holding s.
  const auto after = std::upper_bound(cumulative_.begin(), cumulative_.end(), s);
  const std::size_t i = std::min<std::size_t>(
      static_cast<std::size_t>(std::max<std::ptrdiff_t>(after - cumulative_.begin() - 1, 0)),
      points_.size() - 2);
  const double span = cumulative_[i + 1] - cumulative_[i];
  return points_[i] + ((s - cumulative_[i]) / span) * (points_[i + 1] - points_[i]);
}

double Path::Project(Point2 p, double from, double to) const {
  from = std::clamp(from, 0.0, length());
  to = std::clamp(to, from, length());
  double best_s = from;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < points_.size(); ++i) {
    if (cumulative_[i + 1] < from || cumulative_[i] > to) continue;
    const Point2 edge = points_[i + 1] - points_[i];
    const double span = cumulative_[i + 1] - cumulative_[i];
    double s =
        cumulative_[i] + ((p.x - points_[i].x) * edge.x + (p.y - points_[i].y) * edge.y) / span;
    s = std::clamp(s, std::max(from, cumulative_[i]), std::min(to, cumulative_[i + 1]));
    const double distance = geometry::SquaredNorm(PointAt(s) - p);
    if (distance < best_distance) {
      best_distance = distance;
      best_s = s;
    }
  }
  return best_s;
}

Pose2 Path::StartPose() const {
  const Point2 first = points_[0];
  const Point2 second = points_[1];
  return {first.x, first.y, std::atan2(second.y - first.y, second.x - first.x)};
}

PathFollower::PathFollower(Path path, const ControllerOptions& options)
    : path_(std::move(path)), options_(options) {
  if (!(options.max_speed > 0.0 && options.max_turn_rate > 0.0 && options.max_acceleration > 0.0 &&
        options.max_angular_acceleration > 0.0 && options.lookahead > 0.0)) {
    throw std::invalid_argument("controller speeds, accelerations and lookahead must be positive");
  }
}

Velocity PathFollower::Desired(const Pose2& pose) {
  // Search the projection only a little ahead, so a path that passes the same place twice is
  // followed in order instead of jumping to the later pass.
  progress_ = path_.Project(pose.translation(), progress_, progress_ + 2.0 * options_.lookahead);
  const double remaining = path_.length() - progress_;
  const Point2 end = path_.points().back();
  if (remaining <= options_.lookahead && geometry::SquaredNorm(end - pose.translation()) <=
                                             options_.goal_tolerance * options_.goal_tolerance) {
    arrived_ = true;
  }
  if (arrived_) return {};

  const Point2 target = path_.PointAt(progress_ + options_.lookahead);
  const Pose2 carrot = geometry::Relative(pose, {target.x, target.y, 0.0});
  const double distance = std::hypot(carrot.x, carrot.y);
  const double bearing = std::atan2(carrot.y, carrot.x);
  if (std::abs(bearing) > options_.turn_in_place_angle) {
    return {0.0, std::copysign(options_.max_turn_rate, bearing)};
  }
  // Pure pursuit: the arc through the carrot has curvature 2·sin(bearing)/distance.
  const double curvature = 2.0 * std::sin(bearing) / std::max(distance, 1e-6);
  // Brake so as to stop at the end; a small creep speed guarantees the end is reached.
  constexpr double kCreepSpeed = 0.02;
  double speed =
      std::min(options_.max_speed,
               std::max(std::sqrt(2.0 * options_.max_acceleration * remaining), kCreepSpeed));
  if (std::abs(speed * curvature) > options_.max_turn_rate) {
    speed = options_.max_turn_rate / std::abs(curvature);
  }
  return {speed, speed * curvature};
}

Velocity PathFollower::Update(const Pose2& pose, Velocity current, double dt) {
  const Velocity desired = Desired(pose);
  const double max_dv = options_.max_acceleration * dt;
  const double max_dw = options_.max_angular_acceleration * dt;
  return {current.linear + std::clamp(desired.linear - current.linear, -max_dv, max_dv),
          current.angular + std::clamp(desired.angular - current.angular, -max_dw, max_dw)};
}

}  // namespace dgmap::sim
