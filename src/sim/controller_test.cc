#include "sim/controller.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

namespace dgmap::sim {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(AdvanceTest, IntegratesArcsExactly) {
  // 0.4 m/s at 0.5 rad/s: a circle of radius 0.8 m; a quarter of it takes π seconds.
  geometry::Pose2 pose;
  const Velocity velocity{0.4, 0.5};
  const int steps = 1000;
  for (int i = 0; i < steps; ++i) pose = Advance(pose, velocity, kPi / steps);
  EXPECT_NEAR(pose.x, 0.8, 1e-12);
  EXPECT_NEAR(pose.y, 0.8, 1e-12);
  EXPECT_NEAR(pose.theta, kPi / 2, 1e-12);
  // One step of the same total duration lands on the same pose.
  const geometry::Pose2 once = Advance({}, velocity, kPi);
  EXPECT_NEAR(once.x, pose.x, 1e-12);
  EXPECT_NEAR(once.y, pose.y, 1e-12);
  const geometry::Pose2 straight = Advance({1.0, 2.0, kPi / 2}, {0.5, 0.0}, 2.0);
  EXPECT_NEAR(straight.x, 1.0, 1e-12);
  EXPECT_NEAR(straight.y, 3.0, 1e-12);
}

TEST(PathTest, ParametrisesByArcLength) {
  const Path path({{0, 0}, {3, 0}, {3, 4}});
  EXPECT_DOUBLE_EQ(path.length(), 7.0);
  EXPECT_EQ(path.PointAt(1.5), (geometry::Point2{1.5, 0.0}));
  EXPECT_EQ(path.PointAt(5.0), (geometry::Point2{3.0, 2.0}));
  EXPECT_EQ(path.PointAt(99.0), (geometry::Point2{3.0, 4.0}));
  EXPECT_NEAR(path.Project({2.0, 0.3}, 0.0, 7.0), 2.0, 1e-12);
  EXPECT_NEAR(path.Project({3.4, 1.0}, 0.0, 7.0), 4.0, 1e-12);
  // Restricted to a window, the projection stays inside it.
  EXPECT_NEAR(path.Project({3.4, 1.0}, 0.0, 2.5), 2.5, 1e-12);
  EXPECT_NEAR(path.StartPose().theta, 0.0, 1e-15);
  EXPECT_THROW(Path({{1, 1}, {1, 1}}), std::invalid_argument);
}

struct Drive {
  std::vector<geometry::Pose2> poses;
  std::vector<Velocity> velocities;
};

Drive DriveAlong(const std::vector<geometry::Point2>& points, const ControllerOptions& options) {
  PathFollower follower(Path(points), options);
  Drive drive;
  geometry::Pose2 pose = follower.path().StartPose();
  Velocity velocity;
  const double dt = 0.01;
  for (int step = 0; step < 200000; ++step) {
    drive.poses.push_back(pose);
    drive.velocities.push_back(velocity);
    if (follower.arrived() && velocity.linear == 0.0 && velocity.angular == 0.0) break;
    velocity = follower.Update(pose, velocity, dt);
    pose = Advance(pose, velocity, dt);
  }
  return drive;
}

TEST(PathFollowerTest, FollowsASquareWithinTheSpeedAndAccelerationLimits) {
  const ControllerOptions options;
  const std::vector<geometry::Point2> square{{0, 0}, {4, 0}, {4, 4}, {0, 4}, {0, 0}};
  const Drive drive = DriveAlong(square, options);
  ASSERT_TRUE(drive.velocities.back().linear == 0.0 && drive.velocities.back().angular == 0.0)
      << "did not arrive";
  EXPECT_LT(std::hypot(drive.poses.back().x, drive.poses.back().y), options.goal_tolerance + 1e-3);
  const Path path(square);
  double worst_deviation = 0.0;
  for (std::size_t i = 0; i < drive.poses.size(); ++i) {
    const Velocity v = drive.velocities[i];
    EXPECT_LE(std::abs(v.linear), options.max_speed + 1e-12);
    EXPECT_LE(std::abs(v.angular), options.max_turn_rate + 1e-12);
    if (i > 0) {
      EXPECT_LE(std::abs(v.linear - drive.velocities[i - 1].linear),
                options.max_acceleration * 0.01 + 1e-12);
      EXPECT_LE(std::abs(v.angular - drive.velocities[i - 1].angular),
                options.max_angular_acceleration * 0.01 + 1e-12);
    }
    const geometry::Point2 p = drive.poses[i].translation();
    const geometry::Point2 nearest = path.PointAt(path.Project(p, 0.0, path.length()));
    worst_deviation = std::max(worst_deviation, std::sqrt(geometry::SquaredNorm(p - nearest)));
  }
  // Pure pursuit cuts the corners a little; it never strays far.
  EXPECT_LT(worst_deviation, 0.4);
  // 16 m at ≤ 0.4 m/s with four slowed corners: between 40 s and a minute.
  const double seconds = 0.01 * static_cast<double>(drive.poses.size());
  EXPECT_GT(seconds, 40.0);
  EXPECT_LT(seconds, 60.0);
}

TEST(PathFollowerTest, TurnsInPlaceWhereThePathDoublesBack) {
  const Drive drive = DriveAlong({{0, 0}, {3, 0}, {0, 0.01}}, ControllerOptions{});
  const geometry::Pose2& end = drive.poses.back();
  EXPECT_LT(std::hypot(end.x, end.y - 0.01), 0.06);
  // Somewhere it stood still and turned.
  const bool turned_in_place =
      std::any_of(drive.velocities.begin(), drive.velocities.end(),
                  [](Velocity v) { return v.linear == 0.0 && std::abs(v.angular) > 0.49; });
  EXPECT_TRUE(turned_in_place);
  EXPECT_NEAR(std::abs(end.theta), kPi, 0.3);
}

}  // namespace
}  // namespace dgmap::sim
