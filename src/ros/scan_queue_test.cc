#include "ros/scan_queue.h"

#include <gtest/gtest.h>

#include <thread>
#include <vector>

namespace dgmap::rosnode {
namespace {

TEST(ScanQueue, AFullQueueDropsItsOldestItemAndCountsIt) {
  ScanQueue<int> queue(3);
  EXPECT_FALSE(queue.Push(1));
  EXPECT_FALSE(queue.Push(2));
  EXPECT_FALSE(queue.Push(3));
  EXPECT_TRUE(queue.Push(4));
  EXPECT_TRUE(queue.Push(5));
  EXPECT_EQ(queue.dropped(), 2u);
  EXPECT_EQ(queue.high_water(), 3u);
  EXPECT_EQ(queue.Pop(), 3);
  EXPECT_EQ(queue.Pop(), 4);
  EXPECT_EQ(queue.Pop(), 5);
  EXPECT_EQ(queue.size(), 0u);
}

TEST(ScanQueue, CloseHandsOutWhatIsQueuedThenNothing) {
  ScanQueue<int> queue(10);
  queue.Push(1);
  queue.Push(2);
  queue.Close();
  EXPECT_TRUE(queue.Push(3));  // too late: dropped, and counted
  EXPECT_EQ(queue.dropped(), 1u);
  EXPECT_EQ(queue.Pop(), 1);
  EXPECT_EQ(queue.Pop(), 2);
  EXPECT_EQ(queue.Pop(), std::nullopt);
}

TEST(ScanQueue, CloseWakesAWaitingConsumer) {
  ScanQueue<int> queue(1);
  std::optional<int> popped = 42;
  std::thread consumer([&] { popped = queue.Pop(); });
  queue.Close();
  consumer.join();
  EXPECT_EQ(popped, std::nullopt);
}

// Whatever the interleaving, every pushed item is either consumed, in order, or counted dropped.
TEST(ScanQueue, EveryItemIsConsumedOrCounted) {
  ScanQueue<int> queue(4);
  std::vector<int> consumed;
  std::thread consumer([&] {
    while (std::optional<int> item = queue.Pop()) consumed.push_back(*item);
  });
  constexpr int kItems = 20000;
  for (int i = 0; i < kItems; ++i) queue.Push(i);
  queue.Close();
  consumer.join();
  EXPECT_EQ(consumed.size() + queue.dropped(), static_cast<std::size_t>(kItems));
  for (std::size_t i = 1; i < consumed.size(); ++i) ASSERT_LT(consumed[i - 1], consumed[i]);
}

}  // namespace
}  // namespace dgmap::rosnode
