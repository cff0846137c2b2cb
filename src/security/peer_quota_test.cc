// A peer's share and the process's total both bound what is taken; giving back frees it for
// anyone; giving back more than was taken, or for a peer that holds nothing, changes nothing.

#include "security/peer_quota.h"

#include <gtest/gtest.h>

namespace dgmap::security {
namespace {

TEST(PeerQuota, OnePeerStopsAtItsShareAndOthersStillGetTheirs) {
  PeerQuota quota(/*per_peer=*/2, /*total=*/5);
  EXPECT_TRUE(quota.Take("mallory"));
  EXPECT_TRUE(quota.Take("mallory"));
  EXPECT_FALSE(quota.Take("mallory"));
  EXPECT_EQ(quota.used("mallory"), 2u);
  EXPECT_TRUE(quota.Take("alice"));
  EXPECT_EQ(quota.used(), 3u);
}

TEST(PeerQuota, TheProcessTotalBoundsManyPeers) {
  PeerQuota quota(/*per_peer=*/2, /*total=*/3);
  EXPECT_TRUE(quota.Take("a", 2));
  EXPECT_FALSE(quota.Take("b", 2));  // would pass the total: nothing taken
  EXPECT_EQ(quota.used("b"), 0u);
  EXPECT_TRUE(quota.Take("b"));
  EXPECT_FALSE(quota.Take("c"));
  quota.Give("a");
  EXPECT_TRUE(quota.Take("c"));
  EXPECT_EQ(quota.used(), 3u);
}

TEST(PeerQuota, GivingBackMoreThanHeldOrForAStrangerChangesNothingElse) {
  PeerQuota quota(/*per_peer=*/4, /*total=*/4);
  EXPECT_TRUE(quota.Take("a", 3));
  quota.Give("stranger", 10);
  EXPECT_EQ(quota.used(), 3u);
  quota.Give("a", 10);
  EXPECT_EQ(quota.used(), 0u);
  EXPECT_EQ(quota.used("a"), 0u);
  EXPECT_TRUE(quota.Take("b", 4));
  EXPECT_FALSE(quota.Take("b", 1));
}

TEST(PeerQuota, AnAmountNearTheTypesLimitDoesNotWrapAround) {
  PeerQuota quota(/*per_peer=*/8, /*total=*/8);
  EXPECT_TRUE(quota.Take("a", 5));
  EXPECT_FALSE(quota.Take("a", ~std::size_t{0} - 2));
  EXPECT_EQ(quota.used(), 5u);
}

TEST(PeerQuota, ALeaseGivesBackWhenItEndsAndOnceWhenMoved) {
  PeerQuota quota(/*per_peer=*/2, /*total=*/2);
  {
    std::optional<PeerQuota::Lease> first = quota.Lend("a");
    ASSERT_TRUE(first);
    std::optional<PeerQuota::Lease> second = quota.Lend("a");
    ASSERT_TRUE(second);
    EXPECT_FALSE(quota.Lend("a"));
    PeerQuota::Lease moved = std::move(*first);
    first.reset();  // moved from: gives nothing back
    EXPECT_EQ(quota.used("a"), 2u);
  }
  EXPECT_EQ(quota.used(), 0u);
}

}  // namespace
}  // namespace dgmap::security
