#include "sim/laser.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

namespace dgmap::sim {
namespace {

constexpr double kPi = std::numbers::pi;

SegmentWorld SquareRoom() {
  return SegmentWorld({{{0, 0}, {4, 0}}, {{4, 0}, {4, 4}}, {{4, 4}, {0, 4}}, {{0, 4}, {0, 0}}});
}

// A noise-free laser with five beams at −90°, −45°, 0°, 45°, 90°.
LaserOptions ExactLaser() {
  LaserOptions laser = CustomLaser(kPi, 5, 10.0);
  laser.range_noise = 0.0;
  laser.range_resolution = 0.0;
  laser.miss_probability = 0.0;
  return laser;
}

TEST(LaserModelTest, MeasuresHandComputedRangesAtKnownBeamAngles) {
  const SegmentWorld room = SquareRoom();
  const LaserModel laser(ExactLaser(), 1);
  const geometry::LaserScan scan = laser.Measure(room, {1.0, 1.0, 0.0}, 12.5, 0);
  ASSERT_EQ(scan.beam_count(), 5u);
  EXPECT_DOUBLE_EQ(scan.stamp, 12.5);
  EXPECT_NEAR(scan.beam_angle(0), -kPi / 2, 1e-12);
  EXPECT_NEAR(scan.beam_angle(4), kPi / 2, 1e-12);
  const std::vector<double> expected{1.0, std::sqrt(2.0), 3.0, 3.0 * std::sqrt(2.0), 3.0};
  for (std::size_t i = 0; i < 5; ++i)
    EXPECT_NEAR(scan.ranges[i], expected[i], 1e-6) << "beam " << i;
}

TEST(LaserModelTest, ARotatedRobotAndARotatedMountTurnTheBeams) {
  const SegmentWorld room = SquareRoom();
  // Robot turned by +90°: beam 2 (0°) now looks at +y, 3 m to the wall.
  const LaserModel straight(ExactLaser(), 1);
  const geometry::LaserScan turned_robot = straight.Measure(room, {1.0, 1.0, kPi / 2}, 0.0, 0);
  EXPECT_NEAR(turned_robot.ranges[2], 3.0, 1e-6);
  EXPECT_NEAR(turned_robot.ranges[0], 3.0, 1e-6);  // −90° of +90° is +x
  EXPECT_NEAR(turned_robot.ranges[4], 1.0, 1e-6);  // +90° of +90° is −x
  // Laser mounted 0.5 m ahead and turned by −90° on a robot facing +x at (1, 2): beam 2 looks at −y
  // from (1.5, 2), 2 m to the wall; beam 0 (−90° more) looks at −x, 1.5 m.
  LaserOptions mounted = ExactLaser();
  mounted.mount = {0.5, 0.0, -kPi / 2};
  const LaserModel laser(mounted, 1);
  const geometry::LaserScan scan = laser.Measure(room, {1.0, 2.0, 0.0}, 0.0, 0);
  EXPECT_NEAR(scan.ranges[2], 2.0, 1e-6);
  EXPECT_NEAR(scan.ranges[0], 1.5, 1e-6);
  EXPECT_NEAR(scan.ranges[4], 2.5, 1e-6);  // +x from x = 1.5
  EXPECT_EQ(scan.mount, mounted.mount);
}

TEST(LaserModelTest, ReadingsBeyondMaxRangeReportMaxRangeAsNoReturn) {
  const SegmentWorld room = SquareRoom();
  LaserOptions short_laser = ExactLaser();
  short_laser.range_max = 2.0;
  const LaserModel laser(short_laser, 1);
  const geometry::LaserScan scan = laser.Measure(room, {1.0, 1.0, 0.0}, 0.0, 0);
  EXPECT_NEAR(scan.ranges[0], 1.0, 1e-6);
  EXPECT_NEAR(scan.ranges[1], std::sqrt(2.0), 1e-6);
  for (const std::size_t i : {2u, 3u, 4u}) {
    EXPECT_EQ(scan.ranges[i], 2.0f) << "beam " << i;
    EXPECT_FALSE(scan.is_valid(i));
  }
  EXPECT_TRUE(scan.is_valid(0));
}

TEST(LaserModelTest, NoiseHasTheConfiguredSigmaAndMissesTheirProbability) {
  const SegmentWorld room = SquareRoom();
  LaserOptions noisy = CustomLaser(2.0 * kPi / 3.0, 101, 10.0);
  noisy.range_noise = 0.02;
  noisy.range_resolution = 0.0;
  noisy.miss_probability = 0.05;
  LaserOptions exact = noisy;
  exact.range_noise = 0.0;
  exact.miss_probability = 0.0;
  const LaserModel noisy_laser(noisy, 3);
  const LaserModel exact_laser(exact, 3);
  double sum = 0.0;
  double sum_squares = 0.0;
  int readings = 0;
  int misses = 0;
  for (std::uint64_t n = 0; n < 400; ++n) {
    const geometry::Pose2 pose{2.0, 2.0, 0.01 * static_cast<double>(n)};
    const geometry::LaserScan measured = noisy_laser.Measure(room, pose, 0.0, n);
    const geometry::LaserScan truth = exact_laser.Measure(room, pose, 0.0, n);
    for (std::size_t i = 0; i < measured.beam_count(); ++i) {
      if (measured.ranges[i] == 10.0f) {
        ++misses;
        continue;
      }
      const double error = measured.ranges[i] - truth.ranges[i];
      sum += error;
      sum_squares += error * error;
      ++readings;
    }
  }
  const int beams = 400 * 101;
  EXPECT_NEAR(static_cast<double>(misses) / beams, 0.05, 0.005);
  EXPECT_NEAR(sum / readings, 0.0, 0.001);
  EXPECT_NEAR(std::sqrt(sum_squares / readings), 0.02, 0.001);
}

TEST(LaserModelTest, ReadingsAreRoundedToTheDeviceResolution) {
  const SegmentWorld room = SquareRoom();
  LaserOptions laser_options = ExactLaser();
  laser_options.range_resolution = 0.01;
  const LaserModel laser(laser_options, 1);
  const geometry::LaserScan scan = laser.Measure(room, {1.0, 1.0, 0.0}, 0.0, 0);
  EXPECT_FLOAT_EQ(scan.ranges[1], 1.41f);  // √2 = 1.41421…
  EXPECT_FLOAT_EQ(scan.ranges[3], 4.24f);  // 3√2 = 4.24264…
}

TEST(LaserPresetTest, PresetsHaveTheDevicesLayouts) {
  const LaserOptions lms = LaserPreset("lms200");
  EXPECT_EQ(lms.beams, 181);
  EXPECT_NEAR(lms.angle_min, -kPi / 2, 1e-15);
  EXPECT_NEAR(lms.angle_min + 180 * lms.angle_increment, kPi / 2, 1e-12);
  EXPECT_EQ(lms.range_max, 80.0);
  const LaserOptions urg = LaserPreset("urg04lx");
  EXPECT_EQ(urg.beams, 682);
  EXPECT_EQ(urg.range_max, 4.0);
  const double fov = 681 * urg.angle_increment;
  EXPECT_NEAR(fov * 180.0 / kPi, 239.4, 0.05);
  EXPECT_NEAR(urg.angle_min, -fov / 2, 1e-12);
  EXPECT_THROW(LaserPreset("lms291"), std::invalid_argument);
}

TEST(LaserPresetTest, CustomLaserSpreadsBeamsOverTheFieldOfViewWithBothEndsIncluded) {
  const LaserOptions custom = CustomLaser(kPi / 2, 91, 12.0);
  EXPECT_NEAR(custom.angle_min, -kPi / 4, 1e-15);
  EXPECT_NEAR(custom.angle_min + 90 * custom.angle_increment, kPi / 4, 1e-12);
  // A full circle does not measure the same direction twice.
  const LaserOptions circle = CustomLaser(2 * kPi, 360, 12.0);
  EXPECT_NEAR(circle.angle_increment, kPi / 180, 1e-15);
  EXPECT_THROW(CustomLaser(kPi, 1, 10.0), std::invalid_argument);
  EXPECT_THROW(CustomLaser(0.0, 10, 10.0), std::invalid_argument);
}

}  // namespace
}  // namespace dgmap::sim
