#include "geometry/pose.h"

#include <gtest/gtest.h>

#include <numbers>

#include "geometry/laser_scan.h"

namespace dgmap::geometry {
namespace {

constexpr double kPi = std::numbers::pi;

void ExpectNear(const Pose2& a, const Pose2& b, double tolerance = 1e-12) {
  EXPECT_NEAR(a.x, b.x, tolerance);
  EXPECT_NEAR(a.y, b.y, tolerance);
  EXPECT_NEAR(NormalizeAngle(a.theta - b.theta), 0.0, tolerance);
}

TEST(NormalizeAngle, WrapsIntoHalfOpenRange) {
  EXPECT_DOUBLE_EQ(NormalizeAngle(0.5), 0.5);
  EXPECT_NEAR(NormalizeAngle(3 * kPi), -kPi, 1e-12);
  EXPECT_NEAR(NormalizeAngle(-3 * kPi / 2), kPi / 2, 1e-12);
  EXPECT_NEAR(NormalizeAngle(7.0), 7.0 - 2 * kPi, 1e-12);
  EXPECT_NEAR(NormalizeAngle(-100.0), -100.0 + 32 * kPi, 1e-12);
  EXPECT_GE(NormalizeAngle(kPi), -kPi);
  EXPECT_LT(NormalizeAngle(kPi), kPi);
}

TEST(Pose2, ComposeWithInverseIsIdentity) {
  const Pose2 a{1.5, -2.0, 0.7};
  ExpectNear(Compose(a, Inverse(a)), Pose2{});
  ExpectNear(Compose(Inverse(a), a), Pose2{});
}

TEST(Pose2, ComposeKnownValues) {
  const Pose2 a{1.0, 0.0, kPi / 2};
  const Pose2 b{1.0, 0.0, 0.0};
  ExpectNear(Compose(a, b), Pose2{1.0, 1.0, kPi / 2});
}

TEST(Pose2, RelativeUndoesCompose) {
  const Pose2 a{3.0, 1.0, -2.5};
  const Pose2 b{-0.4, 0.9, 2.9};
  ExpectNear(Relative(a, Compose(a, b)), b);
  ExpectNear(Compose(a, Relative(a, b)), b);
}

TEST(Pose2, TransformMatchesCompose) {
  const Pose2 a{0.3, -1.2, 1.1};
  const Point2 p{2.0, -0.5};
  const Pose2 composed = Compose(a, Pose2{p.x, p.y, 0.0});
  const Point2 transformed = Transform(a, p);
  EXPECT_NEAR(transformed.x, composed.x, 1e-12);
  EXPECT_NEAR(transformed.y, composed.y, 1e-12);
}

TEST(Pose2, InterpolateTakesShorterArc) {
  const Pose2 a{0.0, 0.0, kPi - 0.1};
  const Pose2 b{2.0, 4.0, -kPi + 0.1};
  const Pose2 mid = Interpolate(a, b, 0.5);
  EXPECT_NEAR(mid.x, 1.0, 1e-12);
  EXPECT_NEAR(mid.y, 2.0, 1e-12);
  EXPECT_NEAR(std::abs(mid.theta), kPi, 1e-12);
}

TEST(LaserScan, ValidityRules) {
  LaserScan scan;
  scan.range_min = 0.1;
  scan.range_max = 10.0;
  scan.ranges = {0.0f, 0.05f, 5.0f, 10.0f, 11.0f, std::numeric_limits<float>::quiet_NaN(),
                 std::numeric_limits<float>::infinity(), -1.0f};
  const bool expected[] = {false, false, true, false, false, false, false, false};
  for (std::size_t i = 0; i < scan.ranges.size(); ++i) EXPECT_EQ(scan.is_valid(i), expected[i]) << i;
}

TEST(LaserScan, UpsideDownMirrorsBeamAngles) {
  LaserScan scan;
  scan.angle_min = -1.0;
  scan.angle_increment = 0.25;
  scan.ranges.assign(9, 1.0f);
  MirrorUpsideDown(scan);
  EXPECT_DOUBLE_EQ(scan.beam_angle(0), 1.0);
  EXPECT_DOUBLE_EQ(scan.beam_angle(8), -1.0);
}

}  // namespace
}  // namespace dgmap::geometry
