#include "realtime/scan_queue.h"

#include <gtest/gtest.h>

#include <string>
#include <thread>
#include <vector>

namespace dgmap::realtime {
namespace {

// The item of these tests: a stamp and a payload standing for the ranges.
struct Scan {
  int stamp = 0;
  std::string ranges;
};

ScanQueue<Scan> QueueOf(std::size_t capacity, std::size_t dropped_capacity = 10000) {
  return ScanQueue<Scan>(
      capacity, [](Scan& scan) { scan.ranges.clear(); }, dropped_capacity);
}

TEST(ScanQueue, AFullQueueDropsTheOldestScanAndKeepsItsStampInOrder) {
  ScanQueue<Scan> queue = QueueOf(3);
  EXPECT_FALSE(queue.Push({1, "a"}));
  EXPECT_FALSE(queue.Push({2, "b"}));
  EXPECT_FALSE(queue.Push({3, "c"}));
  EXPECT_TRUE(queue.Push({4, "d"}));
  EXPECT_TRUE(queue.Push({5, "e"}));
  EXPECT_EQ(queue.dropped(), 2u);
  EXPECT_EQ(queue.high_water(), 3u);
  EXPECT_EQ(queue.size(), 3u);  // scans waiting; the two dropped ones do not count
  const std::vector<std::pair<int, bool>> expected = {
      {1, true}, {2, true}, {3, false}, {4, false}, {5, false}};
  for (const auto& [stamp, dropped] : expected) {
    const auto entry = queue.Pop();
    ASSERT_TRUE(entry);
    EXPECT_EQ(entry->item.stamp, stamp);
    EXPECT_EQ(entry->scan_dropped, dropped);
    // The payload of a dropped scan is released, the others' are intact.
    EXPECT_EQ(entry->item.ranges.empty(), dropped) << stamp;
  }
  EXPECT_EQ(queue.size(), 0u);
}

TEST(ScanQueue, DroppedEntriesBeyondTheirCapacityAreForgottenOldestFirst) {
  ScanQueue<Scan> queue = QueueOf(1, /*dropped_capacity=*/2);
  for (int stamp = 1; stamp <= 5; ++stamp) queue.Push({stamp, "x"});
  // Scans 1-4 were dropped; 1 and 2 are forgotten, 3 and 4 remain as dropped entries.
  EXPECT_EQ(queue.dropped(), 4u);
  EXPECT_EQ(queue.forgotten(), 2u);
  queue.Close();
  std::vector<int> stamps;
  while (const auto entry = queue.Pop()) stamps.push_back(entry->item.stamp);
  EXPECT_EQ(stamps, (std::vector<int>{3, 4, 5}));
}

TEST(ScanQueue, CloseHandsOutWhatIsQueuedThenNothing) {
  ScanQueue<Scan> queue = QueueOf(10);
  queue.Push({1, "a"});
  queue.Push({2, "b"});
  queue.Close();
  EXPECT_TRUE(queue.Push({3, "c"}));  // too late: dropped whole, and counted
  EXPECT_EQ(queue.dropped(), 1u);
  EXPECT_EQ(queue.Pop()->item.stamp, 1);
  EXPECT_EQ(queue.Pop()->item.stamp, 2);
  EXPECT_EQ(queue.Pop(), std::nullopt);
}

TEST(ScanQueue, CloseWakesAWaitingConsumer) {
  ScanQueue<Scan> queue = QueueOf(1);
  bool got_nothing = false;
  std::thread consumer([&] { got_nothing = !queue.Pop().has_value(); });
  queue.Close();
  consumer.join();
  EXPECT_TRUE(got_nothing);
}

// Whatever the interleaving, every pushed item comes out once, in order, with its scan or counted
// as dropped; only the forgotten ones are missing, and they are counted too.
TEST(ScanQueue, EveryItemIsConsumedInOrderOrCounted) {
  ScanQueue<Scan> queue = QueueOf(4, /*dropped_capacity=*/64);
  std::vector<int> consumed;
  std::size_t dropped_seen = 0;
  std::thread consumer([&] {
    while (const auto entry = queue.Pop()) {
      consumed.push_back(entry->item.stamp);
      dropped_seen += entry->scan_dropped ? 1 : 0;
    }
  });
  constexpr int kItems = 20000;
  for (int i = 0; i < kItems; ++i) queue.Push({i, "r"});
  queue.Close();
  consumer.join();
  EXPECT_EQ(consumed.size() + queue.forgotten(), static_cast<std::size_t>(kItems));
  EXPECT_EQ(dropped_seen + queue.forgotten(), queue.dropped());
  EXPECT_LE(queue.high_water(), 4u);
  for (std::size_t i = 1; i < consumed.size(); ++i) ASSERT_LT(consumed[i - 1], consumed[i]);
}

}  // namespace
}  // namespace dgmap::realtime
