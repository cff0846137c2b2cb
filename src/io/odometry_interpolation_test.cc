#include "io/odometry_interpolation.h"

#include <gtest/gtest.h>

#include <numbers>
#include <vector>

namespace dgmap::io {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(InterpolateOdometry, LinearBetweenTheBracketingSamples) {
  const std::vector<OdometrySample> samples = {
      {1.0, {0, 0, 0}}, {2.0, {1, 2, 0.2}}, {4.0, {3, 2, 0.4}}};
  const InterpolatedOdometry middle = InterpolateOdometry(samples, 1.25);
  EXPECT_FALSE(middle.clamped);
  EXPECT_DOUBLE_EQ(middle.pose.x, 0.25);
  EXPECT_DOUBLE_EQ(middle.pose.y, 0.5);
  EXPECT_DOUBLE_EQ(middle.pose.theta, 0.05);
  const InterpolatedOdometry later = InterpolateOdometry(samples, 3.0);
  EXPECT_DOUBLE_EQ(later.pose.x, 2.0);
  EXPECT_DOUBLE_EQ(later.pose.theta, 0.3);
}

TEST(InterpolateOdometry, ExactAtSamplesIncludingTheLast) {
  const std::vector<OdometrySample> samples = {{1.0, {0, 0, 0}}, {2.0, {1, 2, 0.2}}};
  EXPECT_EQ(InterpolateOdometry(samples, 1.0).pose, samples[0].pose);
  EXPECT_FALSE(InterpolateOdometry(samples, 1.0).clamped);
  EXPECT_EQ(InterpolateOdometry(samples, 2.0).pose, samples[1].pose);
  EXPECT_FALSE(InterpolateOdometry(samples, 2.0).clamped);
}

TEST(InterpolateOdometry, NearestAndClampedOutsideTheStream) {
  const std::vector<OdometrySample> samples = {{1.0, {0, 0, 0}}, {2.0, {1, 2, 0.2}}};
  const InterpolatedOdometry before = InterpolateOdometry(samples, 0.5);
  EXPECT_TRUE(before.clamped);
  EXPECT_EQ(before.pose, samples[0].pose);
  const InterpolatedOdometry after = InterpolateOdometry(samples, 9.0);
  EXPECT_TRUE(after.clamped);
  EXPECT_EQ(after.pose, samples[1].pose);
  const std::vector<OdometrySample> single = {{5.0, {1, 1, 1}}};
  EXPECT_FALSE(InterpolateOdometry(single, 5.0).clamped);
  EXPECT_TRUE(InterpolateOdometry(single, 5.1).clamped);
}

TEST(InterpolateOdometry, AngleTakesTheShorterArcAcrossPi) {
  const std::vector<OdometrySample> samples = {{0.0, {0, 0, kPi - 0.1}}, {1.0, {0, 0, -kPi + 0.1}}};
  const double theta = InterpolateOdometry(samples, 0.25).pose.theta;
  EXPECT_NEAR(theta, kPi - 0.05, 1e-12);
  EXPECT_NEAR(std::abs(InterpolateOdometry(samples, 0.5).pose.theta), kPi, 1e-12);
}

TEST(OdometryAt, PreviousIsTheLastSampleAtOrBeforeTheStamp) {
  const std::vector<OdometrySample> samples = {
      {1.0, {0, 0, 0}}, {2.0, {1, 2, 0.2}}, {4.0, {3, 2, 0.4}}};
  EXPECT_EQ(OdometryAt(samples, 1.9, OdometryAtScan::kPrevious).pose, samples[0].pose);
  EXPECT_EQ(OdometryAt(samples, 2.0, OdometryAtScan::kPrevious).pose, samples[1].pose);
  EXPECT_EQ(OdometryAt(samples, 3.999, OdometryAtScan::kPrevious).pose, samples[1].pose);
  EXPECT_FALSE(OdometryAt(samples, 3.999, OdometryAtScan::kPrevious).clamped);
  EXPECT_TRUE(OdometryAt(samples, 0.5, OdometryAtScan::kPrevious).clamped);
  EXPECT_EQ(OdometryAt(samples, 0.5, OdometryAtScan::kPrevious).pose, samples[0].pose);
  EXPECT_TRUE(OdometryAt(samples, 5.0, OdometryAtScan::kPrevious).clamped);
  EXPECT_FALSE(OdometryAt(samples, 4.0, OdometryAtScan::kPrevious).clamped);
  // Interpolated is InterpolateOdometry.
  EXPECT_EQ(OdometryAt(samples, 1.25, OdometryAtScan::kInterpolated).pose,
            InterpolateOdometry(samples, 1.25).pose);
}

}  // namespace
}  // namespace dgmap::io
