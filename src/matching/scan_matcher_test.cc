#include "matching/scan_matcher.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <vector>

#include "testing/synthetic_room.h"

namespace dgmap::matching {
namespace {

using geometry::LaserScan;
using geometry::Point2;
using geometry::Pose2;

using testing::Room;
using testing::Segment;
LaserScan Simulate(const std::vector<Segment>& walls, const Pose2& pose) { return testing::SimulateScan(walls, pose); }

grid::OccupancyGrid MapFrom(const std::vector<Segment>& walls, const std::vector<Pose2>& poses,
                            const MatcherOptions& options) {
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.05, .xmin = -6, .ymin = -6, .xmax = 6, .ymax = 6});
  for (const Pose2& pose : poses) IntegrateScan(map, pose, PrepareScan(Simulate(walls, pose), options));
  return map;
}

TEST(PrepareScan, BeamSelection) {
  LaserScan scan;
  scan.angle_min = 0.0;
  scan.angle_increment = 0.1;
  scan.range_max = 10.0;
  scan.ranges = {1.0f, 9.0f, 0.0f, 4.0f, 5.0f, 10.0f};
  MatcherOptions options;
  options.maxUrange = 5.0;
  options.lskip = 1;  // every second beam: 1, 3, 5
  const PreparedScan prepared = PrepareScan(scan, options);
  ASSERT_EQ(prepared.beams.size(), 6u);
  const bool matched[] = {false, false, false, true, false, false};
  const bool registered[] = {true, false, false, true, false, false};
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(prepared.beams[i].matched, matched[i]) << i;
    EXPECT_EQ(prepared.beams[i].registered, registered[i]) << i;
  }
  EXPECT_DOUBLE_EQ(prepared.usable_range, 5.0);
}

TEST(HillClimb, RecoversKnownPoseFromPerturbedStarts) {
  const auto walls = Room();
  const MatcherOptions options;
  const Pose2 truth{0.3, -0.2, 0.15};
  const grid::OccupancyGrid map = MapFrom(walls, {{0, 0, 0}, {0.5, 0.4, 0.3}}, options);
  const PreparedScan scan = PrepareScan(Simulate(walls, truth), options);
  const Pose2 perturbations[] = {{0.08, 0.0, 0.0}, {-0.06, 0.07, 0.0}, {0.0, 0.0, 0.06},
                                 {0.05, -0.05, -0.05}, {-0.1, -0.08, 0.04}};
  for (const Pose2& p : perturbations) {
    const Pose2 start{truth.x + p.x, truth.y + p.y, truth.theta + p.theta};
    const MatchResult result = HillClimb(map, start, scan, options);
    // Within about half a cell (the map's resolution is 0.05 m).
    EXPECT_NEAR(result.pose.x, truth.x, 0.03) << p.x << " " << p.y << " " << p.theta;
    EXPECT_NEAR(result.pose.y, truth.y, 0.03);
    EXPECT_NEAR(result.pose.theta, truth.theta, 0.01);
    EXPECT_GE(result.evaluations, 1 + 6 * (options.iterations + 1));
    EXPECT_GT(result.score, Score(map, start, scan, options));
  }
}

TEST(MatchParticle, MinimumScoreKeepsTheMotionPose) {
  const auto walls = Room();
  MatcherOptions options;
  options.minimumScore = 1e9;
  const grid::OccupancyGrid map = MapFrom(walls, {{0, 0, 0}}, options);
  const Pose2 start{0.05, 0.02, 0.01};
  const MatchResult result = MatchParticle(map, start, PrepareScan(Simulate(walls, {}), options), options);
  EXPECT_EQ(result.pose, start);
}

TEST(Likelihood, MissedBeamsCostNullLikelihood) {
  const MatcherOptions options;
  const grid::OccupancyGrid empty(grid::GridOptions{});
  const PreparedScan scan = PrepareScan(Simulate(Room(), {}), options);
  const LikelihoodAndScore l = Likelihood(empty, {}, scan, options);
  EXPECT_EQ(l.matched_beams, 0);
  EXPECT_NEAR(l.log_likelihood, -0.5 / options.lsigma * 361, 1e-9);
  EXPECT_DOUBLE_EQ(l.score, 0.0);
}

// The free-cell check done right: of two hit cells one behind the other along the beam, only the
// front one (whose neighbour towards the laser is free) may match.
TEST(Score, HitBehindAnotherHitIsRejected) {
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.05, .xmin = -1, .ymin = -1, .xmax = 3, .ymax = 1});
  const auto front = map.CellCenter({40, 0});
  const auto back = map.CellCenter({41, 0});
  map.AddHit(front);
  map.AddHit(back);
  LaserScan scan;
  scan.angle_min = 0.0;
  scan.angle_increment = 0.01;
  scan.range_max = 30.0;
  scan.ranges = {static_cast<float>(back.x)};
  MatcherOptions options;
  options.kernelSize = 1;
  const Pose2 pose{0.0, back.y, 0.0};
  // GMapping's behaviour (no effective check): the back cell matches at distance 0.
  EXPECT_NEAR(Score(map, pose, PrepareScan(scan, options), options), 1.0, 1e-6);
  options.freeCellCheck = true;
  // Matched against the front cell, 0.05 m away, not the back cell at distance 0.
  EXPECT_NEAR(Score(map, pose, PrepareScan(scan, options), options), std::exp(-0.05 * 0.05 / options.sigma), 1e-6);
}

TEST(ImprovedProposal, SamplesAroundTheOptimumAndWeightsByTheNormaliser) {
  const auto walls = Room();
  MatcherOptions plain;
  MatcherOptions improved = plain;
  improved.improved_proposal = true;
  const grid::OccupancyGrid map = MapFrom(walls, {{0, 0, 0}}, plain);
  const Pose2 start{0.04, -0.03, 0.02};
  const PreparedScan scan = PrepareScan(Simulate(walls, {}), plain);
  const MatchResult a = MatchParticle(map, start, scan, plain);
  const MatchResult zero = MatchParticle(map, start, scan, improved, {0.0, 0.0, 0.0});
  const MatchResult noisy = MatchParticle(map, start, scan, improved, {1.5, -1.0, 2.0});
  // Hill climbing is unchanged; the proposal mean stays within the sampled window.
  EXPECT_EQ(a.score, zero.score);
  EXPECT_LE(std::abs(zero.pose.x - a.pose.x), improved.llsamplerange);
  EXPECT_LE(std::abs(zero.pose.theta - a.pose.theta), improved.lasamplerange);
  // The weight is log Σ exp(l_j) over samples that include the optimum, so it exceeds its likelihood.
  EXPECT_GT(zero.log_likelihood, a.log_likelihood);
  // The noise moves the sampled pose, and only it.
  EXPECT_NE(noisy.pose, zero.pose);
  EXPECT_EQ(noisy.log_likelihood, zero.log_likelihood);
  EXPECT_EQ(zero.evaluations, a.evaluations - 1 + 27);
}

// Grisetti, Stachniss and Burgard 2007, Algorithm 1 and eqs. (10)-(12): around the match's optimum
// x*, K poses x_j are evaluated, τ_j = p(z | m, x_j) (the motion prior p(x_j | x', u) is taken as
// flat over so small a window, as GMapping does), η = Σ τ_j, μ = Σ x_j τ_j / η, Σ = Σ τ_j (x_j − μ)
// (x_j − μ)ᵀ / η, and the new pose is drawn from N(μ, Σ). Recomputed here from Likelihood() on the
// 3 × 3 × 3 lattice the defaults give (llsamplerange = llsamplestep = 0.01, lasamplerange =
// lasamplestep = 0.005); the pose MatchParticle draws for noise e_k is μ + column k of the Cholesky
// factor L of Σ, so the three unit noises give L and with it Σ = L Lᵀ.
TEST(ImprovedProposal, MeanAndCovarianceAreThoseOfGrisettiEtAl2007) {
  const auto walls = Room();
  MatcherOptions options;
  options.improved_proposal = true;
  const grid::OccupancyGrid map = MapFrom(walls, {{0, 0, 0}, {0.5, 0.4, 0.3}}, options);
  const PreparedScan scan = PrepareScan(Simulate(walls, {0.2, 0.1, 0.05}), options);
  const Pose2 start{0.24, 0.07, 0.07};
  const MatchResult optimum = HillClimb(map, start, scan, options);
  ASSERT_GT(optimum.score, options.minimumScore);

  double eta = 0.0, max_log = -std::numeric_limits<double>::infinity();
  struct Sample {
    double d[3];
    double log_tau;
  };
  std::vector<Sample> samples;
  for (int i = -1; i <= 1; ++i)
    for (int j = -1; j <= 1; ++j)
      for (int k = -1; k <= 1; ++k) {
        const Sample sample{{i * options.llsamplestep, j * options.llsamplestep, k * options.lasamplestep}, 0.0};
        const Pose2 pose{optimum.pose.x + sample.d[0], optimum.pose.y + sample.d[1], optimum.pose.theta + sample.d[2]};
        samples.push_back({{sample.d[0], sample.d[1], sample.d[2]}, Likelihood(map, pose, scan, options).log_likelihood});
        max_log = std::max(max_log, samples.back().log_tau);
      }
  double mean[3] = {0, 0, 0}, covariance[3][3] = {};
  for (const Sample& s : samples) {
    const double tau = std::exp(s.log_tau - max_log);
    eta += tau;
    for (int a = 0; a < 3; ++a) mean[a] += tau * s.d[a];
  }
  for (double& m : mean) m /= eta;
  for (const Sample& s : samples) {
    const double tau = std::exp(s.log_tau - max_log) / eta;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) covariance[a][b] += tau * (s.d[a] - mean[a]) * (s.d[b] - mean[b]);
  }

  const MatchResult zero = MatchParticle(map, start, scan, options, {0.0, 0.0, 0.0});
  EXPECT_NEAR(zero.pose.x - optimum.pose.x, mean[0], 1e-12);
  EXPECT_NEAR(zero.pose.y - optimum.pose.y, mean[1], 1e-12);
  EXPECT_NEAR(zero.pose.theta - optimum.pose.theta, mean[2], 1e-12);
  EXPECT_NEAR(zero.log_likelihood, max_log + std::log(eta), 1e-9);  // log η, the weight
  double factor[3][3];
  for (int k = 0; k < 3; ++k) {
    ProposalNoise unit{0.0, 0.0, 0.0};
    unit[static_cast<std::size_t>(k)] = 1.0;
    const MatchResult drawn = MatchParticle(map, start, scan, options, unit);
    factor[0][k] = drawn.pose.x - zero.pose.x;
    factor[1][k] = drawn.pose.y - zero.pose.y;
    factor[2][k] = geometry::NormalizeAngle(drawn.pose.theta - zero.pose.theta);
  }
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double product = 0.0;
      for (int k = 0; k < 3; ++k) product += factor[a][k] * factor[b][k];
      EXPECT_NEAR(product, covariance[a][b], 1e-9 + 1e-6 * std::abs(covariance[a][b])) << a << "," << b;
    }

  // Why it is worse than plain GMapping (docs/ACCURACY-ANALYSIS.md): GMapping's likelihood is
  // nearly flat over a window this small (lsigma = 0.075, 1 cm moves a beam's endpoint by 1 cm at
  // most: a few tenths of a nat over the whole scan), so Σ is the lattice's own spread, (2/3) ·
  // step² if τ were flat, not the scan's: every update adds 0.8 cm and 0.23° of noise to every
  // particle, and η differs little between particles.
  const double flat_xx = 2.0 / 3.0 * options.llsamplestep * options.llsamplestep;
  const double flat_tt = 2.0 / 3.0 * options.lasamplestep * options.lasamplestep;
  EXPECT_GT(covariance[0][0], 0.5 * flat_xx);
  EXPECT_GT(covariance[1][1], 0.5 * flat_xx);
  EXPECT_GT(covariance[2][2], 0.5 * flat_tt);
  std::printf("improved proposal: sd x %.4f m, y %.4f m, theta %.5f rad; flat lattice %.4f m, %.5f rad; "
              "tau ratio min/max %.3f\n",
              std::sqrt(covariance[0][0]), std::sqrt(covariance[1][1]), std::sqrt(covariance[2][2]),
              std::sqrt(flat_xx), std::sqrt(flat_tt), [&] {
                double lowest = 0.0;
                for (const Sample& s : samples) lowest = std::min(lowest, s.log_tau - max_log);
                return std::exp(lowest);
              }());
}

TEST(IntegrateScanWithFreeSpace, ClearsCellsAlongTheBeam) {
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.1, .xmin = -1, .ymin = -1, .xmax = 3, .ymax = 1});
  LaserScan scan;
  scan.angle_min = 0.0;
  scan.angle_increment = 0.01;
  scan.range_max = 30.0;
  scan.ranges = {2.0f};
  const MatcherOptions options;
  IntegrateScanWithFreeSpace(map, {0.05, 0.05, 0.0}, PrepareScan(scan, options));
  for (int x = 0; x < 20; ++x) {
    ASSERT_NE(map.Find({x, 0}), nullptr) << x;
    EXPECT_TRUE(map.Find({x, 0})->free()) << x;
  }
  EXPECT_TRUE(map.Find({20, 0})->occupied());
}

// A log may declare any range_max (CARMEN PARAM lines, LaserScan messages with +inf); readings
// beyond a kilometre are still corrupt data. They are no return: neither matched nor registered,
// and no ray is traced for them, so they cannot stretch the maps.
TEST(PrepareScan, ReadingsBeyondAKilometreAreNoReturn) {
  LaserScan scan;
  scan.angle_min = 0.0;
  scan.angle_increment = 0.1;
  scan.range_max = std::numeric_limits<double>::infinity();
  scan.ranges = {5.0f, 999.0f, 1001.0f, 1e7f, 3e38f};
  EXPECT_EQ(scan.implausible_count(), 3u);
  const PreparedScan prepared = PrepareScan(scan, MatcherOptions{});
  const bool used[] = {true, true, false, false, false};
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(prepared.beams[i].matched, used[i]) << i;
    EXPECT_EQ(prepared.beams[i].registered, used[i]) << i;
  }
  scan.ranges = {5.0f, 1e7f, 3e38f};
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.05});
  IntegrateScanWithFreeSpace(map, {0.0, 0.0, 0.0}, PrepareScan(scan, MatcherOptions{}));
  EXPECT_EQ(map.dropped_writes(), 0u);
  grid::CellIndex min, max;
  map.KnownBounds(min, max);
  EXPECT_LT(max.x - min.x, 1000);  // a few patches around the 5 m beam, not kilometres
}

}  // namespace
}  // namespace dgmap::matching
