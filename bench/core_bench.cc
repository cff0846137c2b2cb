// Micro-benchmarks of the per-particle work: the scan matcher and the map update.

#include <benchmark/benchmark.h>

#include "filter/matching_backend.h"
#include "matching/scan_matcher.h"
#include "testing/synthetic_room.h"

namespace dgmap {
namespace {

struct Fixture {
  Fixture() {
    const auto walls = testing::Room();
    map = grid::OccupancyGrid(options_grid);
    for (const geometry::Pose2& pose : {geometry::Pose2{0, 0, 0}, geometry::Pose2{0.5, 0.3, 0.4}})
      matching::IntegrateScan(map, pose, matching::PrepareScan(testing::SimulateScan(walls, pose, 181), options));
    scan = matching::PrepareScan(testing::SimulateScan(walls, truth, 181), options);
  }
  grid::GridOptions options_grid;
  matching::MatcherOptions options;
  grid::OccupancyGrid map;
  matching::PreparedScan scan;
  geometry::Pose2 truth{0.3, -0.2, 0.15};
};

void BM_Score(benchmark::State& state) {
  const Fixture f;
  for (auto _ : state) benchmark::DoNotOptimize(matching::Score(f.map, f.truth, f.scan, f.options));
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(f.scan.beams.size()));
}
BENCHMARK(BM_Score);

void BM_MatchParticle(benchmark::State& state) {
  const Fixture f;
  const geometry::Pose2 start{f.truth.x + 0.05, f.truth.y - 0.04, f.truth.theta + 0.03};
  int evaluations = 0;
  for (auto _ : state) {
    const matching::MatchResult result = matching::MatchParticle(f.map, start, f.scan, f.options);
    evaluations = result.evaluations;
    benchmark::DoNotOptimize(result);
  }
  state.counters["evaluations"] = evaluations;
}
BENCHMARK(BM_MatchParticle);

void BM_IntegrateScanSharedMap(benchmark::State& state) {
  // Registering into a map whose patches are shared with another particle: the copy-on-write cost
  // every particle pays after resampling.
  const Fixture f;
  for (auto _ : state) {
    grid::OccupancyGrid copy = f.map;
    matching::IntegrateScan(copy, f.truth, f.scan);
    benchmark::DoNotOptimize(copy);
  }
}
BENCHMARK(BM_IntegrateScanSharedMap);

void BM_IntegrateScanOwnMap(benchmark::State& state) {
  Fixture f;
  for (auto _ : state) matching::IntegrateScan(f.map, f.truth, f.scan);
}
BENCHMARK(BM_IntegrateScanOwnMap);

void BM_IntegrateScanWithFreeSpace(benchmark::State& state) {
  Fixture f;
  for (auto _ : state) matching::IntegrateScanWithFreeSpace(f.map, f.truth, f.scan);
}
BENCHMARK(BM_IntegrateScanWithFreeSpace);

}  // namespace
}  // namespace dgmap

BENCHMARK_MAIN();
