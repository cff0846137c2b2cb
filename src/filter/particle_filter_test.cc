#include "filter/particle_filter.h"

#include <gtest/gtest.h>

#include <numeric>

#include "testing/synthetic_room.h"

namespace dgmap::filter {
namespace {

// A back end that returns scripted log-likelihoods and records what the filter asks of it.
class ScriptedBackend final : public MatchingBackend {
 public:
  std::function<double(int slot)> log_likelihood = [](int) { return 0.0; };
  int process_calls = 0;
  std::vector<std::vector<int>> resamplings;

  void Start(int particle_count, const matching::MatcherOptions&, const grid::GridOptions& grid) override {
    maps_.assign(static_cast<std::size_t>(particle_count), grid::OccupancyGrid(grid));
  }
  std::vector<matching::MatchResult> ProcessParticles(const ScanStep& step, std::span<const ParticleWork> work) override {
    ++process_calls;
    std::vector<matching::MatchResult> results(work.size());
    for (std::size_t i = 0; i < work.size(); ++i) {
      results[i].pose = work[i].predicted;
      results[i].log_likelihood = step.match ? log_likelihood(static_cast<int>(i)) : 0.0;
    }
    return results;
  }
  void Resample(std::span<const int> parents) override { resamplings.emplace_back(parents.begin(), parents.end()); }
  const grid::OccupancyGrid& Map(int slot) override { return maps_[static_cast<std::size_t>(slot)]; }

 private:
  std::vector<grid::OccupancyGrid> maps_;
};

geometry::SensorFrame FrameAt(double x, double theta, double stamp) {
  geometry::SensorFrame frame;
  frame.scan.stamp = stamp;
  frame.odometry = {x, 0.0, theta};
  return frame;
}

SlamOptions Options(int particles) {
  SlamOptions options;
  options.filter.particles = particles;
  options.grid = {.delta = 0.05, .xmin = -5, .ymin = -5, .xmax = 5, .ymax = 5};
  return options;
}

TEST(ParticleFilter, UpdateTriggers) {
  ScriptedBackend backend;
  SlamOptions options = Options(4);
  options.filter.temporalUpdate = 5.0;
  ParticleFilter filter(options, backend);
  EXPECT_TRUE(filter.ProcessScan(FrameAt(0.0, 0.0, 0.0)).processed);    // first scan
  EXPECT_FALSE(filter.ProcessScan(FrameAt(0.6, 0.0, 1.0)).processed);   // 0.6 m
  EXPECT_TRUE(filter.ProcessScan(FrameAt(1.0, 0.0, 2.0)).processed);    // 1.0 m in all
  EXPECT_FALSE(filter.ProcessScan(FrameAt(1.0, 0.3, 3.0)).processed);   // 0.3 rad
  EXPECT_TRUE(filter.ProcessScan(FrameAt(1.0, 0.0, 4.0)).processed);    // 0.3 + 0.3 rad
  EXPECT_FALSE(filter.ProcessScan(FrameAt(1.0, 0.0, 9.0)).processed);   // exactly 5 s: not yet
  EXPECT_TRUE(filter.ProcessScan(FrameAt(1.0, 0.0, 9.5)).processed);    // 5.5 s
  EXPECT_EQ(backend.process_calls, 4);
  EXPECT_EQ(filter.processed_scans(), 4u);
  EXPECT_EQ(filter.frames_seen(), 7u);
  EXPECT_EQ(filter.BestTrajectory().size(), 4u);
  EXPECT_EQ(filter.BestTrajectory().back().frame, 6u);
}

TEST(ParticleFilter, DominantParticleTakesOverOnResampling) {
  ScriptedBackend backend;
  backend.log_likelihood = [](int slot) { return slot == 2 ? 0.0 : -1000.0; };
  ParticleFilter filter(Options(8), backend);
  filter.ProcessScan(FrameAt(0.0, 0.0, 0.0));
  const StepOutcome outcome = filter.ProcessScan(FrameAt(1.2, 0.0, 1.0));
  ASSERT_TRUE(outcome.processed);
  EXPECT_TRUE(outcome.resampled);
  EXPECT_NEAR(outcome.neff, 1.0, 1e-6);
  ASSERT_EQ(backend.resamplings.size(), 2u);
  EXPECT_EQ(backend.resamplings[1], std::vector<int>(8, 2));
  for (const Particle& p : filter.particles()) {
    EXPECT_EQ(p.log_weight, 0.0);     // reset by resampling
    EXPECT_EQ(p.weight_sum, 0.0);     // the lineage of slot 2
  }
}

TEST(ParticleFilter, EqualWeightsDoNotResample) {
  ScriptedBackend backend;
  ParticleFilter filter(Options(10), backend);
  filter.ProcessScan(FrameAt(0.0, 0.0, 0.0));
  const StepOutcome outcome = filter.ProcessScan(FrameAt(1.5, 0.0, 1.0));
  EXPECT_FALSE(outcome.resampled);
  EXPECT_NEAR(outcome.neff, 10.0, 1e-9);
  std::vector<int> identity(10);
  std::iota(identity.begin(), identity.end(), 0);
  EXPECT_EQ(backend.resamplings.back(), identity);
}

TEST(ParticleFilter, LowVarianceResamplingFollowsTheWeights) {
  // Half the particles far better than the others: resampling keeps only the good half, each
  // about twice.
  ScriptedBackend backend;
  backend.log_likelihood = [](int slot) { return slot % 2 == 0 ? 0.0 : -5000.0; };
  ParticleFilter filter(Options(10), backend);
  filter.ProcessScan(FrameAt(0.0, 0.0, 0.0));
  EXPECT_TRUE(filter.ProcessScan(FrameAt(1.5, 0.0, 1.0)).resampled);
  const std::vector<int>& parents = backend.resamplings.back();
  std::vector<int> count(10, 0);
  for (int p : parents) ++count[p];
  for (int slot = 0; slot < 10; ++slot) EXPECT_EQ(count[slot], slot % 2 == 0 ? 2 : 0) << slot;
  EXPECT_TRUE(std::is_sorted(parents.begin(), parents.end()));
}

TEST(ParticleFilter, BestParticleHasTheLargestLineageSum) {
  ScriptedBackend backend;
  backend.log_likelihood = [](int slot) { return -static_cast<double>((slot - 3) * (slot - 3)); };
  SlamOptions options = Options(6);
  options.filter.resampleThreshold = 0.0;  // never resample
  ParticleFilter filter(options, backend);
  filter.ProcessScan(FrameAt(0.0, 0.0, 0.0));
  filter.ProcessScan(FrameAt(1.5, 0.0, 1.0));
  EXPECT_EQ(filter.best_particle(), 3);
}

TEST(ParticleFilter, SameSeedSameBitsDifferentSeedOtherBits) {
  const auto tour = testing::RoomTour(120);
  auto run = [&](std::uint64_t seed) {
    InProcessBackend backend;
    SlamOptions options = Options(10);
    options.filter.seed = seed;
    options.filter.linearUpdate = 0.3;
    options.filter.angularUpdate = 0.2;
    ParticleFilter filter(options, backend);
    for (const auto& frame : tour) filter.ProcessScan(frame);
    return filter.BestTrajectory();
  };
  const auto a = run(5), b = run(5), c = run(6);
  ASSERT_EQ(a.size(), b.size());
  bool differs = false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].pose, b[i].pose);
    if (i < c.size() && !(a[i].pose == c[i].pose)) differs = true;
  }
  EXPECT_TRUE(differs);
  EXPECT_GT(a.size(), 20u);
}

TEST(TrajectoryTree, LongChainsAreFreedWithoutRecursion) {
  TrajectoryHandle leaf;
  for (int i = 0; i < 1'000'000; ++i) leaf = std::make_shared<const TrajectoryNode>(geometry::Pose2{}, i, leaf);
  EXPECT_EQ(leaf->frame(), 999'999u);
  leaf.reset();  // would overflow the stack with recursive destruction
  SUCCEED();
}

TEST(TrajectoryTree, SharedAncestryIsNotCopied) {
  auto root = std::make_shared<const TrajectoryNode>(geometry::Pose2{1, 0, 0}, 0, nullptr);
  auto a = std::make_shared<const TrajectoryNode>(geometry::Pose2{2, 0, 0}, 1, root);
  auto b = std::make_shared<const TrajectoryNode>(geometry::Pose2{3, 0, 0}, 1, root);
  EXPECT_EQ(a->parent(), b->parent());
  const auto unrolled = Unroll(b);
  ASSERT_EQ(unrolled.size(), 2u);
  EXPECT_EQ(unrolled[0].pose.x, 1.0);
  EXPECT_EQ(unrolled[1].pose.x, 3.0);
}

}  // namespace
}  // namespace dgmap::filter
