#include "matching/pose_gaussian.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "testing/synthetic_room.h"

namespace dgmap::matching {
namespace {

using geometry::Pose2;
using testing::Segment;

grid::OccupancyGrid MapFrom(const std::vector<Segment>& walls, const std::vector<Pose2>& poses,
                            const MatcherOptions& options) {
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.05, .xmin = -12, .ymin = -6, .xmax = 12, .ymax = 6});
  for (const Pose2& pose : poses)
    IntegrateScan(map, pose, PrepareScan(testing::SimulateScan(walls, pose), options));
  return map;
}

// A corridor 2 m wide and 40 m long, without features: a scan in it pins y and θ, not x.
std::vector<Segment> Corridor() { return {{{-20, -1}, {20, -1}}, {{-20, 1}, {20, 1}}}; }

TEST(Matrix3, EigenInverseAndRotation) {
  const Matrix3 a = {{{4.0, 1.0, 0.5}, {1.0, 3.0, 0.2}, {0.5, 0.2, 2.0}}};
  std::array<double, 3> values{};
  Matrix3 vectors{};
  EigenSymmetric(a, values, vectors);
  EXPECT_LE(values[0], values[1]);
  EXPECT_LE(values[1], values[2]);
  for (int k = 0; k < 3; ++k) {  // A v = λ v
    for (int i = 0; i < 3; ++i) {
      double av = 0.0;
      for (int j = 0; j < 3; ++j) av += a[i][j] * vectors[j][k];
      EXPECT_NEAR(av, values[static_cast<std::size_t>(k)] * vectors[i][k], 1e-12);
    }
  }
  const Matrix3 inverse = InverseSymmetric(a);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double product = 0.0;
      for (int k = 0; k < 3; ++k) product += a[i][k] * inverse[k][j];
      EXPECT_NEAR(product, i == j ? 1.0 : 0.0, 1e-12);
    }
  }
  const Matrix3 negative = {{{1.0, 0.0, 0.0}, {0.0, -2.0, 0.0}, {0.0, 0.0, 3.0}}};
  const Matrix3 positive = PositivePart(negative);
  EXPECT_NEAR(positive[1][1], 0.0, 1e-15);
  EXPECT_NEAR(positive[2][2], 3.0, 1e-15);
  // A variance along the robot's x axis, turned by 90°, lies along the world's y axis.
  const Matrix3 turned = RotateCovariance(Diagonal(4.0, 1.0, 0.5), std::numbers::pi / 2);
  EXPECT_NEAR(turned[0][0], 1.0, 1e-12);
  EXPECT_NEAR(turned[1][1], 4.0, 1e-12);
  EXPECT_NEAR(turned[2][2], 0.5, 1e-12);
}

TEST(FuseWithPrior, WeighsEachDirectionByItsInformation) {
  const PoseGaussian prior{{1.0, 2.0, 0.1}, Diagonal(0.01, 0.01, 0.01)};
  const Pose2 optimum{1.2, 2.2, 0.3};
  // No information: the prior. Equal information in x, none in y, much in θ.
  const PoseGaussian none = FuseWithPrior(prior, optimum, Matrix3{});
  EXPECT_NEAR(none.mean.x, 1.0, 1e-12);
  EXPECT_NEAR(none.covariance[0][0], 0.01, 1e-12);
  const PoseGaussian fused = FuseWithPrior(prior, optimum, Diagonal(100.0, 0.0, 1e6));
  EXPECT_NEAR(fused.mean.x, 1.1, 1e-9);             // halfway
  EXPECT_NEAR(fused.mean.y, 2.0, 1e-9);             // the prior's
  EXPECT_NEAR(fused.mean.theta, 0.3, 1e-3);         // the match's
  EXPECT_NEAR(fused.covariance[0][0], 0.005, 1e-9);  // halved
  EXPECT_NEAR(fused.covariance[1][1], 0.01, 1e-9);
  // Angles across ±π: the match 0.2 rad beyond π fused halfway with a prior at π − 0.1.
  const PoseGaussian wrapped = FuseWithPrior({{0, 0, std::numbers::pi - 0.1}, Diagonal(1, 1, 0.01)},
                                             {0, 0, -std::numbers::pi + 0.1}, Diagonal(0, 0, 100.0));
  EXPECT_NEAR(std::abs(wrapped.mean.theta), std::numbers::pi, 1e-9);
}

TEST(SurfaceInformation, ACorridorPinsAcrossAndTurnsOnly) {
  const MatcherOptions options;
  const PreparedScan scan = PrepareScan(testing::SimulateScan(Corridor(), {0.0, 0.1, 0.02}), options);
  const Matrix3 information = SurfaceInformation(scan, options);
  EXPECT_GT(information[1][1], 1e3);
  EXPECT_GT(information[2][2], 1e3);
  EXPECT_LT(information[0][0], 1e-3 * information[1][1]);
  // Turned by 90°, the same scan pins the world's x instead.
  const Matrix3 world = RotateCovariance(information, std::numbers::pi / 2);
  EXPECT_LT(world[1][1], 1e-3 * world[0][0]);
  // The room's walls and boxes pin every direction.
  const PreparedScan room = PrepareScan(testing::SimulateScan(testing::Room(), {0.3, -0.2, 0.15}), options);
  std::array<double, 3> values{};
  Matrix3 vectors{};
  EigenSymmetric(SurfaceInformation(room, options), values, vectors);
  EXPECT_GT(values[0], 100.0);
}

TEST(MatchWithPrior, KeepsThePriorAlongACorridorAndTheMatchAcrossIt) {
  const MatcherOptions options;
  const auto walls = Corridor();
  const grid::OccupancyGrid map = MapFrom(walls, {{-2, 0, 0}, {0, 0, 0}, {2, 0, 0}}, options);
  const Pose2 truth{0.0, 0.0, 0.0};
  const PreparedScan scan = PrepareScan(testing::SimulateScan(walls, truth), options);
  // The prior is 0.15 m ahead, 0.06 m to the side and 0.04 rad off, each with σ 0.1.
  const PoseGaussian prior{{0.15, 0.06, 0.04}, Diagonal(0.01, 0.01, 0.01)};
  const PriorMatch result = MatchWithPrior(map, prior, scan, options, BeamInformation::kResiduals);
  ASSERT_TRUE(result.matched);
  EXPECT_NEAR(result.posterior.mean.y, 0.0, 0.01);
  EXPECT_NEAR(result.posterior.mean.theta, 0.0, 0.005);
  EXPECT_NEAR(result.posterior.mean.x, 0.15, 0.02);  // nothing in the scan says otherwise
  EXPECT_GT(result.posterior.covariance[0][0], 0.5 * 0.01);
  EXPECT_LT(result.posterior.covariance[1][1], 0.02 * 0.02);

  // A match at or below minimumScore leaves the prior as it was.
  MatcherOptions strict = options;
  strict.minimumScore = 1e9;
  const PriorMatch failed = MatchWithPrior(map, prior, scan, strict, BeamInformation::kResiduals);
  EXPECT_FALSE(failed.matched);
  EXPECT_EQ(failed.posterior.mean, prior.mean);
}

}  // namespace
}  // namespace dgmap::matching
