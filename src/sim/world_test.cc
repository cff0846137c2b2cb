#include "sim/world.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include "sim/builtin_worlds.h"
#include "sim/random.h"

namespace dgmap::sim {
namespace {

using geometry::Point2;

constexpr double kPi = std::numbers::pi;

Point2 Direction(double angle) { return {std::cos(angle), std::sin(angle)}; }

// A 4 × 4 m room with its corner at the origin.
std::vector<Segment> SquareRoom() {
  return {{{0, 0}, {4, 0}}, {{4, 0}, {4, 4}}, {{4, 4}, {0, 4}}, {{0, 4}, {0, 0}}};
}

TEST(SegmentWorldTest, HitsTheWallsOfASquareRoomAtHandComputedDistances) {
  const SegmentWorld room(SquareRoom());
  const Point2 origin{1.0, 1.0};
  // Straight at each wall.
  EXPECT_NEAR(*room.CastRay(origin, Direction(0.0), 10.0), 3.0, 1e-12);
  EXPECT_NEAR(*room.CastRay(origin, Direction(kPi / 2), 10.0), 3.0, 1e-12);
  EXPECT_NEAR(*room.CastRay(origin, Direction(kPi), 10.0), 1.0, 1e-12);
  EXPECT_NEAR(*room.CastRay(origin, Direction(-kPi / 2), 10.0), 1.0, 1e-12);
  // Into the far corner: 3·√2. At 30° the right wall (x = 4) is 3 / cos 30° away.
  EXPECT_NEAR(*room.CastRay(origin, Direction(kPi / 4), 10.0), 3.0 * std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(*room.CastRay(origin, Direction(kPi / 6), 10.0), 3.0 / std::cos(kPi / 6), 1e-12);
  // At 60° the top wall (y = 4) comes first: 3 / sin 60°.
  EXPECT_NEAR(*room.CastRay(origin, Direction(kPi / 3), 10.0), 3.0 / std::sin(kPi / 3), 1e-12);
  // At −135° into the near corner: √2.
  EXPECT_NEAR(*room.CastRay(origin, Direction(-3 * kPi / 4), 10.0), std::sqrt(2.0), 1e-12);
}

TEST(SegmentWorldTest, ReportsNothingBeyondMaxRange) {
  const SegmentWorld room(SquareRoom());
  EXPECT_FALSE(room.CastRay({1, 1}, Direction(0.0), 2.99).has_value());
  EXPECT_TRUE(room.CastRay({1, 1}, Direction(0.0), 3.01).has_value());
  // Looking out of an open wall.
  const SegmentWorld wall(std::vector<Segment>{{{0, 0}, {0, 4}}});
  EXPECT_FALSE(wall.CastRay({1, 1}, Direction(0.0), 100.0).has_value());
}

TEST(SegmentWorldTest, RaysFromOutsideTheWallsEnterTheBucketGrid) {
  const SegmentWorld room(SquareRoom());
  EXPECT_NEAR(*room.CastRay({-10.0, 2.0}, Direction(0.0), 100.0), 10.0, 1e-12);
  EXPECT_NEAR(*room.CastRay({2.0, 20.0}, Direction(-kPi / 2), 100.0), 16.0, 1e-12);
  EXPECT_FALSE(room.CastRay({-10.0, 2.0}, Direction(kPi), 100.0).has_value());
}

TEST(SegmentWorldTest, ARayThroughASharedCornerDoesNotSlipBetweenTheWalls) {
  const SegmentWorld room(SquareRoom());
  for (const Point2 origin : {Point2{2, 2}, Point2{1, 1}, Point2{3, 3}}) {
    const double expected = std::hypot(4.0 - origin.x, 4.0 - origin.y);
    const auto hit = room.CastRay(origin, Direction(kPi / 4), 100.0);
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(*hit, expected, 1e-9);
  }
}

TEST(SegmentWorldTest, BucketedSearchAgreesWithTestingEverySegmentInTheOffice) {
  const BuiltinWorld office = OfficeWorld();
  const SegmentWorld world(office.walls);
  int hits = 0;
  for (std::uint64_t i = 0; i < 20000; ++i) {
    const Point2 origin{-2.0 + 44.0 * UniformOpen(7, RandomStream::kLaserRange, i, 0),
                        -2.0 + 34.0 * UniformOpen(7, RandomStream::kLaserRange, i, 1)};
    const Point2 direction = Direction(2.0 * kPi * UniformOpen(7, RandomStream::kLaserRange, i, 2));
    const auto fast = world.CastRay(origin, direction, 30.0);
    const auto slow = world.CastRayThroughAll(origin, direction, 30.0);
    ASSERT_EQ(fast.has_value(), slow.has_value()) << "ray " << i;
    if (fast) {
      ++hits;
      ASSERT_DOUBLE_EQ(*fast, *slow) << "ray " << i;
    }
  }
  EXPECT_GT(hits, 15000);
}

TEST(GridWorldTest, StopsWhereTheRayEntersAnOccupiedCell) {
  // 10 × 10 cells of 0.1 m; column 8 is a wall, and cell (3, 6) a post.
  std::vector<std::uint8_t> cells(100, 0);
  for (int y = 0; y < 10; ++y) cells[y * 10 + 8] = 1;
  cells[6 * 10 + 3] = 1;
  const GridWorld grid(cells, 10, 10, 0.1);
  // From (0.25, 0.25) along +x the wall's face is at x = 0.8.
  EXPECT_NEAR(*grid.CastRay({0.25, 0.25}, Direction(0.0), 5.0), 0.55, 1e-12);
  // Along +y from (0.35, 0.05) the post's lower face is at y = 0.6.
  EXPECT_NEAR(*grid.CastRay({0.35, 0.05}, Direction(kPi / 2), 5.0), 0.55, 1e-12);
  // Diagonal from (0.05, 0.05): enters column 8 at x = 0.8 (y = 0.8 is still inside the grid).
  EXPECT_NEAR(*grid.CastRay({0.05, 0.05}, Direction(kPi / 4), 5.0), 0.75 * std::sqrt(2.0), 1e-12);
  // Leaving the grid: nothing; max range: nothing.
  EXPECT_FALSE(grid.CastRay({0.25, 0.25}, Direction(kPi), 5.0).has_value());
  EXPECT_FALSE(grid.CastRay({0.25, 0.25}, Direction(0.0), 0.5).has_value());
  // Starting outside the grid.
  EXPECT_NEAR(*grid.CastRay({-1.0, 0.25}, Direction(0.0), 5.0), 1.8, 1e-12);
}

TEST(GridWorldTest, OutlineRunsAlongTheBoundaryOfOccupiedCells) {
  // A 2 × 1 block of occupied cells in a 4 × 3 grid: its outline is a 0.2 × 0.1 m rectangle.
  std::vector<std::uint8_t> cells(12, 0);
  cells[1 * 4 + 1] = cells[1 * 4 + 2] = 1;
  const GridWorld grid(cells, 4, 3, 0.1);
  double length = 0.0;
  for (const Segment& s : grid.outline()) length += std::hypot(s.b.x - s.a.x, s.b.y - s.a.y);
  EXPECT_EQ(grid.outline().size(), 4u);
  EXPECT_NEAR(length, 0.6, 1e-12);
  EXPECT_NEAR(grid.Clearance({0.15, 0.05}), 0.05, 1e-12);
}

}  // namespace
}  // namespace dgmap::sim
