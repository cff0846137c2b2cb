#include "sim/odometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>

namespace dgmap::sim {
namespace {

struct Moments {
  double mean = 0.0;
  double std = 0.0;
};

template <typename Sample>
Moments Measure(int count, Sample&& sample) {
  double sum = 0.0;
  double sum_squares = 0.0;
  for (int i = 0; i < count; ++i) {
    const double value = sample(static_cast<std::uint64_t>(i));
    sum += value;
    sum_squares += value * value;
  }
  const double mean = sum / count;
  return {mean, std::sqrt(sum_squares / count - mean * mean)};
}

constexpr int kSteps = 200000;

TEST(OdometryModelTest, DrivingStraightHasTheConfiguredScaleErrorAndNoise) {
  const OdometryOptions options;
  const OdometryModel odometry(options, 11);
  const double step = 0.004;  // 0.4 m/s for 10 ms
  const Moments forward = Measure(kSteps, [&](std::uint64_t i) {
    return odometry.MeasureIncrement({step, 0.0, 0.0}, i).x / step;
  });
  EXPECT_NEAR(forward.mean, 1.0 + options.translation_scale_error, 0.002);
  // A random walk with σ² = translation_noise² per metre: per step σ = noise·√step.
  EXPECT_NEAR(forward.std * step, options.translation_noise * std::sqrt(step),
              0.02 * options.translation_noise * std::sqrt(step));
  const Moments sideways = Measure(kSteps, [&](std::uint64_t i) {
    return odometry.MeasureIncrement({step, 0.0, 0.0}, i).y;
  });
  EXPECT_NEAR(sideways.mean, 0.0, 1e-5);
  EXPECT_NEAR(sideways.std, options.lateral_noise * std::sqrt(step),
              0.02 * options.lateral_noise * std::sqrt(step));
  // Straight driving turns the odometry by heading_bias per metre.
  const Moments heading = Measure(kSteps, [&](std::uint64_t i) {
    return odometry.MeasureIncrement({step, 0.0, 0.0}, i).theta / step;
  });
  EXPECT_NEAR(heading.mean, options.heading_bias, 0.001);
  EXPECT_NEAR(heading.std * step, options.rotation_noise_per_metre * std::sqrt(step),
              0.02 * options.rotation_noise_per_metre * std::sqrt(step));
}

TEST(OdometryModelTest, TurningInPlaceHasTheConfiguredScaleErrorAndNoise) {
  const OdometryOptions options;
  const OdometryModel odometry(options, 12);
  const double turn = 0.005;  // 0.5 rad/s for 10 ms
  const Moments measured = Measure(kSteps, [&](std::uint64_t i) {
    return odometry.MeasureIncrement({0.0, 0.0, turn}, i).theta / turn;
  });
  EXPECT_NEAR(measured.mean, 1.0 + options.rotation_scale_error, 0.002);
  EXPECT_NEAR(measured.std * turn, options.rotation_noise * std::sqrt(turn),
              0.02 * options.rotation_noise * std::sqrt(turn));
  // No translation comes out of a pure turn.
  EXPECT_EQ(odometry.MeasureIncrement({0.0, 0.0, turn}, 5).x, 0.0);
}

TEST(OdometryModelTest, DriftOverADistanceDoesNotDependOnTheStepSize) {
  // 10 m driven in 1 cm or in 1 mm steps: same distance-error spread, since the noise is a
  // random walk in the distance.
  const OdometryModel odometry(OdometryOptions{}, 13);
  const auto spread = [&](double step, int runs) {
    const int steps = static_cast<int>(std::lround(10.0 / step));
    return Measure(runs, [&](std::uint64_t run) {
      double x = 0.0;
      for (int k = 0; k < steps; ++k)
        x += odometry.MeasureIncrement({step, 0.0, 0.0}, run * 100000 + k).x;
      return x;
    });
  };
  const Moments coarse = spread(0.01, 2000);
  const Moments fine = spread(0.001, 400);
  const double expected = OdometryOptions{}.translation_noise * std::sqrt(10.0);
  const double scaled = 10.0 * (1.0 + OdometryOptions{}.translation_scale_error);
  EXPECT_NEAR(coarse.mean, scaled, 0.01);
  EXPECT_NEAR(fine.mean, scaled, 0.01);
  EXPECT_NEAR(coarse.std, expected, 0.1 * expected);
  EXPECT_NEAR(fine.std, expected, 0.15 * expected);
}

TEST(OdometryModelTest, ExactOdometryWhenAllErrorsAreZero) {
  OdometryOptions perfect;
  perfect.translation_scale_error = perfect.rotation_scale_error = perfect.heading_bias = 0.0;
  perfect.translation_noise = perfect.lateral_noise = perfect.rotation_noise = 0.0;
  perfect.rotation_noise_per_metre = 0.0;
  const OdometryModel odometry(perfect, 1);
  const geometry::Pose2 increment{0.003, 0.0001, 0.002};
  EXPECT_EQ(odometry.MeasureIncrement(increment, 42), increment);
}

}  // namespace
}  // namespace dgmap::sim
