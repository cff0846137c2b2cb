// Patch synchronisation: keyed maps, the cache, the ledger, the bundle builder, and that the
// missing-patches rule ends a transfer larger than the receiver's cache, whatever the receiver
// keeps between rounds.

#include "transport/patch_sync.h"

#include <gtest/gtest.h>

#include "filter/matching_backend.h"
#include "grid/patch_pool.h"
#include "testing/synthetic_room.h"
#include "testing/transport_support.h"

namespace dgmap::transport {
namespace {

// A map of `count` patches in a row, all named (step, slot).
KeyedMap RowMap(int count, std::uint64_t step, std::uint32_t slot) {
  KeyedMap map;
  for (int px = 0; px < count; ++px) {
    auto patch = grid::NewPatch();
    patch->cells[static_cast<std::size_t>(px)] = grid::Cell{1, 2, 3, 4};
    map.Adopt({step, slot, px, 0}, std::move(patch));
  }
  return map;
}

// Tables that name one content make one patch, however many there are (a bundle's patch budget
// counts contents, so N maps sharing a patch must not make N of them).
TEST(AssembleMap, TablesNamingOneContentShareOnePatch) {
  PatchCache cache(0);
  const PatchContent content{{6, 1, 2, 3}, false, {{5, grid::Cell{1, 1, 1, 1}}}};
  const std::vector<PatchContent> sent{content};
  const ContentIndex contents = IndexContents(sent);
  std::vector<PatchKey> missing;
  const std::int64_t before = grid::LivePatches();
  const KeyedMap a = AssembleMap({}, {content.key}, contents, cache, 9, missing);
  const KeyedMap b = AssembleMap({}, {content.key}, contents, cache, 9, missing);
  EXPECT_TRUE(missing.empty());
  EXPECT_EQ(grid::LivePatches() - before, 1);
  ASSERT_NE(a.Find(2, 3), nullptr);
  EXPECT_EQ(a.Find(2, 3)->get(), b.Find(2, 3)->get());
  EXPECT_EQ((*b.Find(2, 3))->cells[5].visits, 1);
}

TEST(PatchLedger, APeerHoldsWhatItMadeAndWasSentUntilItSaysItLacksIt) {
  PatchLedger ledger;
  const int a = ledger.NewPeer(), b = ledger.NewPeer();
  ledger.Made(a, 5, 2);
  EXPECT_TRUE(ledger.Holds(a, {5, 2, 7, 7}));
  EXPECT_FALSE(ledger.Holds(b, {5, 2, 7, 7}));
  EXPECT_FALSE(ledger.Holds(a, {5, 3, 7, 7}));
  EXPECT_FALSE(ledger.Holds(a, {4, 2, 7, 7}));
  ledger.Sent(b, {5, 2, 7, 7});
  EXPECT_TRUE(ledger.Holds(b, {5, 2, 7, 7}));
  ledger.Lost(a, {5, 2, 7, 7});
  EXPECT_FALSE(ledger.Holds(a, {5, 2, 7, 7}));
  EXPECT_TRUE(ledger.Holds(a, {5, 2, 7, 8})) << "only the patch it named";
  ledger.Made(a, ~std::uint64_t{0}, 1);  // a jump far ahead starts the record afresh
  EXPECT_TRUE(ledger.Holds(a, {~std::uint64_t{0}, 1, 0, 0}));
  EXPECT_FALSE(ledger.Holds(a, {5, 2, 7, 8}));
}

TEST(BundleBuilder, CarriesEachLackingPatchOnceAndRemembersIt) {
  PatchLedger ledger;
  const int peer = ledger.NewPeer();
  const KeyedMap map = RowMap(4, 3, 0);
  ledger.Made(peer, 2, 0);  // not these patches
  ledger.Sent(peer, {3, 0, 1, 0});
  BundleBuilder builder(ledger, peer);
  int asked = 0;
  auto contents = [&]() -> const KeyedMap& { return ++asked, map; };
  builder.Add(map.Table(), contents);
  builder.Add(map.Table(), contents);  // a second particle with the same map
  builder.Add(map.Table(), contents, /*held=*/true);
  PatchBundle bundle = builder.Take();
  EXPECT_EQ(bundle.maps.size(), 3u);
  EXPECT_EQ(bundle.contents.size(), 3u);
  EXPECT_EQ(asked, 1) << "the map's patches are asked for only where some must go";
  for (const PatchKey& key : map.Table()) EXPECT_TRUE(ledger.Holds(peer, key));
  const Resend everything{{}, true};
  BundleBuilder all(ledger, peer, everything);
  all.Add(map.Table(), contents);
  EXPECT_EQ(all.contents(), 4u);
}

// What the receiver keeps of a transfer that missed something, until the next round.
enum class Keeps { kNothing, kAssembledMaps };

// Sender and receiver of one transfer of `maps` maps of 12 patches each, the receiver's cache
// holding nothing and the ledger believing the receiver holds every other patch (it was sent
// them once). Returns the number of MissingPatches answers before the transfer went through (or
// -1 if the sender gave up).
int AnswersUntilComplete(Keeps keeps, int maps) {
  PatchLedger ledger;
  const int peer = ledger.NewPeer();
  std::vector<KeyedMap> sent;
  for (int m = 0; m < maps; ++m) {
    sent.push_back(RowMap(12, 1, static_cast<std::uint32_t>(m)));
    for (const PatchKey& key : sent.back().Table())
      if (key.px % 2 == 1) ledger.Sent(peer, key);
  }
  PatchCache cache(0);
  std::vector<KeyedMap> kept;
  Resend resend;
  int rounds = 0;
  for (;;) {
    BundleBuilder builder(ledger, peer, resend);
    for (const KeyedMap& map : sent)
      builder.Add(map.Table(), [&map]() -> const KeyedMap& { return map; });
    const PatchBundle bundle = builder.Take();
    const ContentIndex contents = IndexContents(bundle.contents);
    std::vector<PatchKey> missing;
    std::vector<KeyedMap> built;
    for (const auto& table : bundle.maps)
      built.push_back(AssembleMap({}, table, contents, cache, 1, missing));
    if (missing.empty()) return rounds;
    kept = keeps == Keeps::kAssembledMaps ? std::move(built) : std::vector<KeyedMap>{};
    resend = {};
    for (const PatchKey& key : missing) {
      ledger.Lost(peer, key);
      resend.again.insert(key);
    }
    switch (NextRetry(rounds)) {
      case Retry::kNamed:
        break;
      case Retry::kEverything:
        resend.everything = true;
        break;
      case Retry::kGiveUp:
        return -1;
    }
  }
}

TEST(MissingPatches, ATransferLargerThanTheCacheEndsWithinThreeAnswers) {
  for (int maps : {1, 3}) {
    // A Stateful worker keeps the maps it assembled (they hold what was found), a Stateless one
    // keeps them as the start of the retry: the named patches are all that is missing next time.
    EXPECT_EQ(AnswersUntilComplete(Keeps::kAssembledMaps, maps), 1);
    // Were nothing kept, each round would miss what the last one found (the livelock of the
    // ACES N = 120 run); the third answer gets every patch.
    EXPECT_EQ(AnswersUntilComplete(Keeps::kNothing, maps), 3);
  }
}

// --- KeyedMap and PatchCache ---------------------------------------------------------------------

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
