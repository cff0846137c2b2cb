// Patch synchronisation: the ledger, the bundle builder, and that the missing-patches rule ends a
// transfer larger than the receiver's cache, whatever the receiver keeps between rounds.

#include "transport/patch_sync.h"

#include <gtest/gtest.h>

#include "grid/patch_pool.h"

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

}  // namespace
}  // namespace dgmap::transport
