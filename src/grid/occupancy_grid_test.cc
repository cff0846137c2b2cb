#include "grid/occupancy_grid.h"

#include <gtest/gtest.h>

#include <thread>

#include "grid/patch_pool.h"

namespace dgmap::grid {
namespace {

GridOptions SmallGrid() {
  return {.delta = 0.05, .xmin = -1.0, .ymin = -1.0, .xmax = 1.0, .ymax = 1.0};
}

TEST(Cell, ValueAndThresholds) {
  Cell cell;
  EXPECT_FALSE(cell.known());
  EXPECT_DOUBLE_EQ(cell.value(), -1.0);
  EXPECT_TRUE(cell.free());
  EXPECT_FALSE(cell.occupied());
  cell.AddHit(0.1, 0.2);
  cell.AddHit(0.3, 0.4);
  EXPECT_TRUE(cell.occupied());
  EXPECT_NEAR(cell.offset_x / Cell::kOffsetScale, 0.2, 1e-4);
  EXPECT_NEAR(cell.offset_y / Cell::kOffsetScale, 0.3, 1e-4);
  for (int i = 0; i < 18; ++i) cell.AddMiss();  // 2 / 20 = 0.1: neither occupied nor free
  EXPECT_FALSE(cell.occupied());
  EXPECT_FALSE(cell.free());
  cell.AddMiss();
  EXPECT_TRUE(cell.free());
}

TEST(Cell, SaturationKeepsTheRatio) {
  Cell cell;
  for (int i = 0; i < 70000; ++i) {
    if (i % 4 == 0)
      cell.AddHit(0.5, 0.5);
    else
      cell.AddMiss();
  }
  EXPECT_NEAR(cell.value(), 0.25, 0.01);
}

TEST(OccupancyGrid, WorldToCellFloorsIncludingNegatives) {
  const OccupancyGrid grid(SmallGrid());
  EXPECT_EQ(grid.WorldToCell({0.0, 0.0}), (CellIndex{0, 0}));
  EXPECT_EQ(grid.WorldToCell({0.049, 0.051}), (CellIndex{0, 1}));
  EXPECT_EQ(grid.WorldToCell({-0.001, -0.05}), (CellIndex{-1, -1}));
  EXPECT_NEAR(grid.CellCenter({-1, 2}).x, -0.025, 1e-12);
  EXPECT_NEAR(grid.CellCenter({-1, 2}).y, 0.125, 1e-12);
}

TEST(OccupancyGrid, MeanHitPointIsKeptInWorldUnits) {
  OccupancyGrid grid(SmallGrid());
  grid.AddHit({-0.012, 0.171});
  grid.AddHit({-0.038, 0.159});
  const CellIndex c = grid.WorldToCell({-0.02, 0.16});
  ASSERT_NE(grid.Find(c), nullptr);
  const geometry::Point2 mean = grid.MeanHit(c, *grid.Find(c));
  EXPECT_NEAR(mean.x, -0.025, 1e-6);
  EXPECT_NEAR(mean.y, 0.165, 1e-6);
  EXPECT_EQ(grid.Find(c)->hits, 2);
}

TEST(OccupancyGrid, CopyOnWriteLeavesTheOriginalUntouched) {
  OccupancyGrid original(SmallGrid());
  original.AddHit({0.17, 0.22});
  OccupancyGrid copy = original;
  EXPECT_EQ(original.unshared_patches(), 0);  // the one patch is shared now
  copy.AddHit({0.18, 0.23});
  copy.AddHit({5.0, 5.0});
  EXPECT_EQ(original.Find({3, 4})->hits, 1);
  EXPECT_EQ(copy.Find({3, 4})->hits, 2);
  EXPECT_EQ(original.Find({100, 100}), nullptr);
  EXPECT_EQ(original.allocated_patches(), 1);
  EXPECT_EQ(copy.allocated_patches(), 2);
  EXPECT_EQ(copy.unshared_patches(), 2);
}

TEST(OccupancyGrid, UnsharedPatchIsWrittenInPlace) {
  OccupancyGrid grid(SmallGrid());
  grid.AddHit({0.07, 0.07});
  const Cell* before = grid.Find({1, 1});
  grid.AddHit({0.07, 0.07});
  EXPECT_EQ(grid.Find({1, 1}), before);
}

TEST(OccupancyGrid, GrowsInEveryDirectionKeepingContent) {
  OccupancyGrid grid(SmallGrid());
  grid.AddHit({0.01, 0.01});
  const int width = grid.width();
  const CellIndex far[] = {{5000, 0}, {-5000, 0}, {0, 7000}, {0, -7000}, {-3000, 4000}};
  for (CellIndex c : far) grid.AddHit(grid.CellCenter(c));
  EXPECT_GT(grid.width(), width);
  EXPECT_EQ(grid.Find({0, 0})->hits, 1);
  for (CellIndex c : far) {
    ASSERT_NE(grid.Find(c), nullptr);
    EXPECT_EQ(grid.Find(c)->hits, 1);
  }
  CellIndex min, max;
  grid.KnownBounds(min, max);
  EXPECT_LE(min.x, -5000);
  EXPECT_GT(max.x, 5000);
  EXPECT_LE(min.y, -7000);
  EXPECT_GT(max.y, 7000);
}

TEST(OccupancyGrid, WritesBeyondTheTableLimitAreDroppedAndCounted) {
  OccupancyGrid grid(SmallGrid());  // 5 cm cells: the limit is a square of 819 m
  grid.AddHit({0.01, 0.01});
  grid.AddHit({600.0, -100.0});  // a big building's map: kept
  EXPECT_EQ(grid.dropped_writes(), 0u);
  ASSERT_NE(grid.Find(grid.WorldToCell({600.0, -100.0})), nullptr);
  // The limit is on the table's area: a table 5 km long and 100 m wide would fit. Kilometres out
  // in both directions, and at coordinates beyond the int range of cell indexes: dropped.
  const geometry::Point2 far[] = {{5000.0, 5000.0}, {0.0, -1e7}, {1e300, -1e300}};
  for (const geometry::Point2 p : far) grid.AddHit(p);
  EXPECT_EQ(grid.dropped_writes(), 3u);
  for (const geometry::Point2 p : far) EXPECT_EQ(grid.Find(grid.WorldToCell(p)), nullptr);
  EXPECT_LE(static_cast<std::int64_t>(grid.width()) * grid.height(), kMaxTablePatches);
  // What was there is untouched.
  EXPECT_EQ(grid.Find({0, 0})->hits, 1);
  EXPECT_EQ(grid.Find(grid.WorldToCell({600.0, -100.0}))->hits, 1);
}

TEST(PatchPool, NewPatchesAreEmptyOrCopiesAndBlocksAreReused) {
  std::shared_ptr<Patch> first = NewPatch();
  for (const Cell& cell : first->cells) ASSERT_EQ(cell.visits, 0);
  first->at(3, 4).AddHit(0.5, 0.5);
  std::shared_ptr<Patch> copy = NewPatch(*first);
  EXPECT_EQ(copy->at(3, 4).hits, 1);
  EXPECT_NE(copy.get(), first.get());
  // A weak reference keeps only the control block: the patch's block is back in the pool at once
  // and the next patch gets it, zeroed.
  std::weak_ptr<Patch> weak = copy;
  const Patch* freed = copy.get();
  copy.reset();
  EXPECT_TRUE(weak.expired());
  std::shared_ptr<Patch> next = NewPatch();
  EXPECT_EQ(next.get(), freed);
  EXPECT_EQ(next->at(3, 4).hits, 0);
}

TEST(PatchPool, PatchesFreedOnAnotherThreadServeThisOne) {
  std::vector<std::shared_ptr<Patch>> patches;
  for (int i = 0; i < 100; ++i) patches.push_back(NewPatch());
  const Patch* last = patches.back().get();
  std::thread([&] { patches.clear(); }).join();  // into the one list, the last freed on top
  const std::shared_ptr<Patch> reused = NewPatch();
  EXPECT_EQ(reused.get(), last);
  EXPECT_EQ(reused->at(0, 0).visits, 0);
}

// The table words the matcher gathers patch addresses from hold them through every change of the
// patch table: new patches, growth on every side, copy-on-write clones and adopted patches. (On
// this toolchain the words are readable, so the matcher's vector kernel is the one tested.)
TEST(OccupancyGrid, PatchTableWordsHoldThePatchAddresses) {
  ASSERT_TRUE(OccupancyGrid::PatchTableReadable());
  OccupancyGrid grid(SmallGrid());
  const auto check = [](const OccupancyGrid& g) {
    for (int row = 0; row < g.height(); ++row) {
      for (int column = 0; column < g.width(); ++column) {
        const std::size_t entry = static_cast<std::size_t>(row) * g.width() + column;
        const auto address = g.patch_table_words()[entry * OccupancyGrid::kPatchTableStride];
        const auto shared = g.SharedPatch(g.origin_x() + column, g.origin_y() + row);
        ASSERT_EQ(address, reinterpret_cast<std::uintptr_t>(shared.get())) << row << ", " << column;
      }
    }
  };
  grid.AddHit({0.1, 0.1});
  grid.AddHit({-30.0, 25.0});  // grows the table left and up
  grid.AddHit({40.0, -35.0});  // right and down
  check(grid);
  const OccupancyGrid copy = grid;  // shares every patch
  grid.AddHit({0.2, 0.1});          // clones the patch at the origin
  EXPECT_NE(grid.FindPatch(0, 0), copy.FindPatch(0, 0));
  check(grid);
  check(copy);
  grid.AdoptPatch(5, 5, NewPatch());
  check(grid);
  EXPECT_NE(grid.FindPatch(5, 5), nullptr);
}

}  // namespace
}  // namespace dgmap::grid
