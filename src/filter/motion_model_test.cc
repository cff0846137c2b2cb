#include "filter/motion_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "filter/counter_random.h"

namespace dgmap::filter {
namespace {

TEST(MotionModel, SigmasAreLinearInTheIncrement) {
  const MotionModelOptions o;  // srr 0.1, srt 0.2, str 0.1, stt 0.2
  const auto s = MotionSigmas({1.0, 0.5, 0.2}, o);
  EXPECT_NEAR(s[0], 0.1 * 1.0 + 0.1 * 0.2 + 0.03 * 0.5, 1e-12);
  EXPECT_NEAR(s[1], 0.1 * 0.5 + 0.1 * 0.2 + 0.03 * 1.0, 1e-12);
  EXPECT_NEAR(s[2], 0.2 * 0.2 + 0.2 * std::sqrt(1.25), 1e-12);
  const auto doubled = MotionSigmas({2.0, 1.0, 0.4}, o);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(doubled[i], 2 * s[i], 1e-12);
}

TEST(MotionModel, ZeroNoiseFollowsOdometryExactly) {
  const geometry::Pose2 before{1.0, 2.0, 0.5}, now{1.5, 2.2, 0.7}, particle{-3.0, 0.0, -1.0};
  const geometry::Pose2 moved = SampleMotion(particle, before, now, {}, {0.0, 0.0, 0.0});
  const geometry::Pose2 expected = geometry::Compose(particle, geometry::Relative(before, now));
  EXPECT_NEAR(moved.x, expected.x, 1e-12);
  EXPECT_NEAR(moved.y, expected.y, 1e-12);
  EXPECT_NEAR(moved.theta, expected.theta, 1e-12);
}

TEST(MotionModel, SampleStatisticsMatchTheSigmas) {
  const MotionModelOptions o;
  const CounterRandom random(7);
  const geometry::Pose2 before{0, 0, 0}, now{0.8, 0.1, 0.3};
  const auto sigma = MotionSigmas(geometry::Relative(before, now), o);
  const int n = 40000;
  double sum[3] = {}, sum2[3] = {};
  for (int i = 0; i < n; ++i) {
    const std::array<double, 3> z = {random.Gaussian(RandomStream::kMotion, 0, i, 0),
                                     random.Gaussian(RandomStream::kMotion, 0, i, 1),
                                     random.Gaussian(RandomStream::kMotion, 0, i, 2)};
    const geometry::Pose2 p = SampleMotion({}, before, now, o, z);
    const double d[3] = {p.x - now.x, p.y - now.y, p.theta - now.theta};
    for (int k = 0; k < 3; ++k) {
      sum[k] += d[k];
      sum2[k] += d[k] * d[k];
    }
  }
  for (int k = 0; k < 3; ++k) {
    const double mean = sum[k] / n;
    const double sd = std::sqrt(sum2[k] / n - mean * mean);
    EXPECT_NEAR(mean, 0.0, 4 * sigma[k] / std::sqrt(n)) << k;
    EXPECT_NEAR(sd / sigma[k], 1.0, 0.02) << k;
  }
}

TEST(CounterRandom, DependsOnlyOnItsKey) {
  const CounterRandom a(42), b(42), other(43);
  std::vector<double> forward, backward;
  for (int slot = 0; slot < 100; ++slot) forward.push_back(a.Uniform(RandomStream::kMotion, 5, slot, 1));
  for (int slot = 99; slot >= 0; --slot) backward.push_back(b.Uniform(RandomStream::kMotion, 5, slot, 1));
  for (int slot = 0; slot < 100; ++slot) {
    EXPECT_EQ(forward[slot], backward[99 - slot]);
    EXPECT_NE(forward[slot], other.Uniform(RandomStream::kMotion, 5, slot, 1));
    EXPECT_NE(forward[slot], a.Uniform(RandomStream::kProposal, 5, slot, 1));
    EXPECT_NE(forward[slot], a.Uniform(RandomStream::kMotion, 6, slot, 1));
  }
}

TEST(CounterRandom, UniformAndGaussianMoments) {
  const CounterRandom random(1);
  const int n = 100000;
  double su = 0, sg = 0, sg2 = 0;
  for (int i = 0; i < n; ++i) {
    const double u = random.Uniform(RandomStream::kResampling, i, 0, 0);
    ASSERT_GT(u, 0.0);
    ASSERT_LT(u, 1.0);
    su += u;
    const double g = random.Gaussian(RandomStream::kMotion, i, 3, 0);
    sg += g;
    sg2 += g * g;
  }
  EXPECT_NEAR(su / n, 0.5, 0.005);
  EXPECT_NEAR(sg / n, 0.0, 0.015);
  EXPECT_NEAR(sg2 / n, 1.0, 0.02);
}

}  // namespace
}  // namespace dgmap::filter
