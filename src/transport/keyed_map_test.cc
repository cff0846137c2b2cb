#include "transport/keyed_map.h"

#include <gtest/gtest.h>

#include "filter/matching_backend.h"
#include "testing/synthetic_room.h"
#include "transport/patch_cache.h"
#include "transport/test_support.h"

namespace dgmap::transport {
namespace {

void Register(KeyedMap& map, const geometry::Pose2& pose, std::uint64_t sequence,
              std::uint32_t slot) {
  const auto scan = dgmap::testing::SimulateScan(dgmap::testing::Room(), pose, 181);
  const matching::PreparedScan prepared = matching::PrepareScan(scan, {});
  matching::IntegrateScan(map.grid(), pose, prepared);
  map.NameChanges(sequence, slot);
}

TEST(KeyedMap, NamesExactlyThePatchesThatChanged) {
  KeyedMap map;
  const auto scan = dgmap::testing::SimulateScan(dgmap::testing::Room(), {0, 0, 0}, 181);
  const matching::PreparedScan prepared = matching::PrepareScan(scan, {});
  matching::IntegrateScan(map.grid(), {0, 0, 0}, prepared);
  const auto first = map.NameChanges(0, 3);
  EXPECT_EQ(first.size(), static_cast<std::size_t>(map.grid().allocated_patches()));
  for (const auto& change : first) {
    EXPECT_EQ(change.key.sequence, 0u);
    EXPECT_EQ(change.key.slot, 3u);
    EXPECT_EQ(change.base, nullptr);
  }
  EXPECT_TRUE(map.NameChanges(1, 3).empty()) << "nothing was written";
  matching::IntegrateScan(map.grid(), {0.5, 0.1, 0.2}, prepared);
  const auto second = map.NameChanges(1, 3);
  ASSERT_FALSE(second.empty());
  for (const auto& change : second) {
    EXPECT_EQ(change.key.sequence, 1u);
    // Copy-on-write: the old patch is untouched, and the diff rebuilds the new one from it.
    const PatchContent content = DiffPatch(change.base.get(), *change.patch, change.key, true);
    const auto rebuilt = ApplyContent(change.base.get(), content);
    EXPECT_EQ(std::memcmp(rebuilt->cells.data(), change.patch->cells.data(), sizeof rebuilt->cells),
              0);
  }
  EXPECT_EQ(map.patch_count(), static_cast<std::size_t>(map.grid().allocated_patches()));
}

TEST(KeyedMap, RebuiltFromItsTableIsTheSameMap) {
  KeyedMap original;
  Register(original, {0, 0, 0}, 0, 1);
  Register(original, {1, 0.5, 0.3}, 1, 1);
  PatchCache cache(std::size_t{64} << 20);
  for (const PatchKey& key : original.Table()) cache.Insert(9, key, *original.Find(key.px, key.py));
  KeyedMap rebuilt;
  for (const PatchKey& key : original.Table()) rebuilt.Adopt(key, cache.Find(9, key));
  EXPECT_TRUE(test::SameGrid(original.grid(), rebuilt.grid()));
  EXPECT_EQ(rebuilt.Table(), original.Table());
  EXPECT_EQ(cache.Find(8, original.Table().front()), nullptr) << "runs are kept apart";
}

TEST(KeyedMap, ReserveGrowsTheTableWithoutTouchingPatches) {
  KeyedMap map;
  Register(map, {0, 0, 0}, 0, 0);
  const auto table = map.Table();
  map.Reserve({map.grid().origin_x() - 10, map.grid().origin_y() - 10, map.grid().width() + 20,
               map.grid().height() + 20});
  EXPECT_EQ(map.Table(), table);
  EXPECT_LE(map.grid().origin_x(), table.front().px - 10);
}

TEST(PatchCache, KeepsWhatMapsHoldAndABudgetOfTheRest) {
  PatchCache cache(3 * sizeof(grid::Patch));
  std::vector<std::shared_ptr<const grid::Patch>> held;
  for (std::uint32_t i = 0; i < 3; ++i) {
    auto patch = std::make_shared<const grid::Patch>();
    held.push_back(patch);
    cache.Insert(1, {0, i, 0, 0}, patch, /*keep=*/false);
  }
  for (std::uint32_t i = 3; i < 10; ++i)
    cache.Insert(1, {0, i, 0, 0}, std::make_shared<const grid::Patch>());
  for (std::uint32_t i = 0; i < 3; ++i)
    EXPECT_NE(cache.Find(1, {0, i, 0, 0}), nullptr) << "held patch " << i;
  for (std::uint32_t i = 3; i < 7; ++i)
    EXPECT_EQ(cache.Find(1, {0, i, 0, 0}), nullptr) << "beyond the budget " << i;
  for (std::uint32_t i = 7; i < 10; ++i)
    EXPECT_NE(cache.Find(1, {0, i, 0, 0}), nullptr) << "kept " << i;
  EXPECT_EQ(cache.kept(), 3u);
  held.clear();
  EXPECT_EQ(cache.Find(1, {0, 0, 0, 0}), nullptr) << "no map holds it and it was not kept";
  cache.Drop(1);
  EXPECT_EQ(cache.names(), 0u);
}

}  // namespace
}  // namespace dgmap::transport
