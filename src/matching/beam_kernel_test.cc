#include "matching/beam_kernel.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "matching/scan_matcher.h"

namespace dgmap::matching {
namespace {

// The scalar search the kernels must reproduce bit for bit (KernelSearch without the free-cell
// check): the nearest occupied cell's mean hit point in the (2k+1)² window, in cell units.
double ReferenceSquared(const grid::OccupancyGrid& map, int kernel, double ex, double ey) {
  const grid::CellIndex hit{grid::CellFloor(ex), grid::CellFloor(ey)};
  const double fx = ex - hit.x, fy = ey - hit.y;
  constexpr double kScale = 1.0 / grid::Cell::kOffsetScale;
  double best = -1.0;
  for (int dx = -kernel; dx <= kernel; ++dx) {
    const double relative_x = fx - dx;
    for (int dy = -kernel; dy <= kernel; ++dy) {
      const grid::Cell* cell = map.Find({hit.x + dx, hit.y + dy});
      if (cell == nullptr || !cell->occupied()) continue;
      const double mx = relative_x - cell->offset_x * kScale;
      const double my = fy - dy - cell->offset_y * kScale;
      const double d2 = mx * mx + my * my;
      if (best < 0.0 || d2 < best) best = d2;
    }
  }
  return best;
}

// A map with hits scattered over several patches (their borders included), misses that make some
// cells free again, and unknown patches between them.
grid::OccupancyGrid ScatteredMap(std::mt19937& random) {
  grid::OccupancyGrid map(grid::GridOptions{.delta = 0.05});
  std::uniform_real_distribution<double> coordinate(-3.0, 3.0);
  for (int i = 0; i < 3000; ++i) {
    const geometry::Point2 p{coordinate(random), coordinate(random)};
    if (p.x > 1.0 && p.y > 1.0) continue;  // one quadrant stays unknown (null patches)
    map.AddHit(p);
    if (i % 5 == 0) {
      for (int k = 0; k < 12; ++k) map.AddMiss(map.WorldToCell(p));  // free: 10·hits ≤ visits
    }
  }
  return map;
}

// Every instruction set this machine runs, not only the one chosen.
class BeamKernel : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override { ASSERT_TRUE(detail::UseVectorTarget(GetParam())); }
  void TearDown() override { detail::UseVectorTarget(detail::RunnableVectorTargets().front()); }
};

TEST_P(BeamKernel, EqualsTheScalarSearchBitForBit) {
  std::mt19937 random(7);
  const grid::OccupancyGrid map = ScatteredMap(random);
  // Endpoints in cell units: inside the map, on patch borders, beyond the table on every side.
  std::uniform_real_distribution<double> coordinate(-90.0, 90.0);
  const std::size_t count = 4 * detail::kBeamPadding;
  std::vector<double> x(count), y(count);
  for (std::size_t i = 0; i < count; ++i) {
    x[i] = coordinate(random);
    y[i] = coordinate(random);
  }
  x[0] = 31.999;  // the last cell of a patch
  y[0] = -0.0001;
  x[1] = 32.0;  // the first cell of the next
  y[1] = 0.0;
  int far = 0, matched = 0;
  for (int kernel = 0; kernel <= detail::kMaxVectorKernel; ++kernel) {
    std::vector<double> squared(count);
    const detail::EndpointBatch batch{x.data(), y.data(), count, 0.25, -0.5};
    detail::NearestSquaredBatch(map, kernel, batch, squared.data());
    std::vector<double> ex(count), ey(count), anywhere(count);
    for (std::size_t i = 0; i < count; ++i) {
      ex[i] = 0.25 + x[i];
      ey[i] = -0.5 + y[i];
    }
    detail::NearestSquaredAnywhere(map, kernel, ex.data(), ey.data(), count, anywhere.data());
    for (std::size_t i = 0; i < count; ++i) {
      const double expected = ReferenceSquared(map, kernel, ex[i], ey[i]);
      EXPECT_EQ(anywhere[i], expected) << "kernel " << kernel << " beam " << i;
      if (squared[i] == detail::kWindowLeavesPatch) {
        ++far;
      } else {
        EXPECT_EQ(squared[i], expected) << "kernel " << kernel << " beam " << i;
      }
      if (expected >= 0.0) ++matched;
    }
  }
  // The cases the comparison is about occurred: matches, misses and windows spanning patches.
  EXPECT_GT(matched, 50);
  EXPECT_GT(far, 10);
}

TEST_P(BeamKernel, WeightsAreTheScalarExponentials) {
  std::vector<double> squared(detail::kBeamPadding);
  for (std::size_t i = 0; i < squared.size(); ++i) squared[i] = 0.37 * static_cast<double>(i) - 1.0;
  squared[3] = 400.0;  // beyond the table: std::exp
  std::vector<double> weights(squared.size());
  detail::ScoreWeights(squared.data(), squared.size(), 0.0025, 20.0, weights.data());
  for (std::size_t i = 0; i < squared.size(); ++i) {
    const double expected =
        squared[i] >= 0.0 ? detail::ExpNegative(squared[i] * 0.0025 * 20.0) : 0.0;
    EXPECT_EQ(weights[i], expected) << i;
  }
  EXPECT_EQ(weights[3], std::exp(-20.0));
}

TEST_P(BeamKernel, EmptyMapMatchesNothing) {
  const grid::OccupancyGrid map;
  std::vector<double> x(detail::kBeamPadding, 1.5), squared(detail::kBeamPadding, 0.0);
  detail::NearestSquaredBatch(map, 1, {x.data(), x.data(), x.size(), 0.0, 0.0}, squared.data());
  for (const double d2 : squared) EXPECT_EQ(d2, -1.0);
}

INSTANTIATE_TEST_SUITE_P(Runnable, BeamKernel, ::testing::ValuesIn(detail::RunnableVectorTargets()),
                         [](const auto& info) { return info.param; });

TEST(BeamKernelDispatch, ChoosesTheBestRunnableInstructionSet) {
  const std::vector<std::string> runnable = detail::RunnableVectorTargets();
  ASSERT_FALSE(runnable.empty());
  EXPECT_EQ(detail::VectorTarget(), runnable.front());
  EXPECT_FALSE(detail::UseVectorTarget("no such instruction set"));
}

}  // namespace
}  // namespace dgmap::matching
