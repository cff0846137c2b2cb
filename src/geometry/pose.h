#pragma once
// 2D rigid-body poses and points: the algebra every other layer speaks.

#include <cmath>
#include <numbers>

namespace dgmap::geometry {

struct Point2 {
  double x = 0.0;
  double y = 0.0;

  friend Point2 operator+(Point2 a, Point2 b) { return {a.x + b.x, a.y + b.y}; }
  friend Point2 operator-(Point2 a, Point2 b) { return {a.x - b.x, a.y - b.y}; }
  friend Point2 operator*(double s, Point2 a) { return {s * a.x, s * a.y}; }
  friend bool operator==(Point2, Point2) = default;
};

inline double SquaredNorm(Point2 p) { return p.x * p.x + p.y * p.y; }

// A pose (x, y, theta) of a frame in a parent frame; theta in radians.
struct Pose2 {
  double x = 0.0;
  double y = 0.0;
  double theta = 0.0;

  Point2 translation() const { return {x, y}; }
  friend bool operator==(const Pose2&, const Pose2&) = default;
};

// Wraps an angle to [-pi, pi).
inline double NormalizeAngle(double angle) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  if (angle >= -std::numbers::pi && angle < std::numbers::pi) return angle;
  angle = std::fmod(angle + std::numbers::pi, kTwoPi);
  if (angle < 0.0) angle += kTwoPi;
  return angle - std::numbers::pi;
}

// a ⊕ b: the pose b, given in frame a, expressed in a's parent frame.
inline Pose2 Compose(const Pose2& a, const Pose2& b) {
  const double c = std::cos(a.theta);
  const double s = std::sin(a.theta);
  return {a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, NormalizeAngle(a.theta + b.theta)};
}

inline Pose2 Inverse(const Pose2& a) {
  const double c = std::cos(a.theta);
  const double s = std::sin(a.theta);
  return {-c * a.x - s * a.y, s * a.x - c * a.y, NormalizeAngle(-a.theta)};
}

// from⁻¹ ⊕ to: the pose `to` expressed in the frame `from`.
inline Pose2 Relative(const Pose2& from, const Pose2& to) {
  const double c = std::cos(from.theta);
  const double s = std::sin(from.theta);
  const double dx = to.x - from.x;
  const double dy = to.y - from.y;
  return {c * dx + s * dy, -s * dx + c * dy, NormalizeAngle(to.theta - from.theta)};
}

// The point p, given in frame `pose`, expressed in the pose's parent frame.
inline Point2 Transform(const Pose2& pose, Point2 p) {
  const double c = std::cos(pose.theta);
  const double s = std::sin(pose.theta);
  return {pose.x + c * p.x - s * p.y, pose.y + s * p.x + c * p.y};
}

// Linear interpolation between two poses (angle along the shorter arc); t in [0, 1].
inline Pose2 Interpolate(const Pose2& a, const Pose2& b, double t) {
  return {a.x + t * (b.x - a.x), a.y + t * (b.y - a.y),
          NormalizeAngle(a.theta + t * NormalizeAngle(b.theta - a.theta))};
}

}  // namespace dgmap::geometry
