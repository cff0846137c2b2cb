// The Stateless requester and work queue driven directly: time and replies in, decisions out.

#include "transport/stateless.h"

#include <gtest/gtest.h>

namespace dgmap::transport {
namespace {

using std::chrono::milliseconds;

Time At(int ms) { return Time{} + milliseconds(1000000 + ms); }

wire::Envelope Reply(std::uint64_t request, std::uint64_t step, std::vector<std::uint32_t> slots) {
  wire::Envelope envelope;
  wire::WorkReply& reply = *envelope.mutable_work_reply();
  reply.set_request(request);
  reply.set_step(step);
  for (std::uint32_t slot : slots) AddResult(reply, slot, {});
  return envelope;
}

wire::Envelope Missing(std::uint64_t request) {
  wire::Envelope envelope;
  envelope.mutable_missing_patches()->set_request(request);
  return envelope;
}

// A requester whose worker has answered a ping.
Requester Live() {
  Requester requester(RequesterTimes{});
  EXPECT_TRUE(requester.WantsPing(At(0)));
  requester.Pinged(At(0), true);
  EXPECT_TRUE(requester.OnPong());
  return requester;
}

TEST(WorkQueue, OwnSlotsFirstThenAnybodysThenTheLongestFromTheBack) {
  WorkQueue queue;
  queue.Begin(std::vector<int>{0, 0, 0, 0, 1, -1, 7}, 2);  // 7: not an executor, anybody's
  EXPECT_EQ(queue.Take(1, 1, 2), std::vector<int>{4});
  EXPECT_EQ(queue.Take(1, 1, 2), std::vector<int>{5});
  EXPECT_EQ(queue.Take(1, 1, 2), std::vector<int>{6});
  EXPECT_EQ(queue.Take(1, 1, 2), std::vector<int>{3}) << "stolen from the back";
  EXPECT_EQ(queue.Take(0, 8, 2), std::vector<int>{0}) << "3 left, 2 executors: 1 at a time";
  queue.GiveBack(9);
  EXPECT_EQ(queue.Take(0, 8, 1), std::vector<int>{1}) << "own first";
  EXPECT_EQ(queue.Take(0, 8, 1), std::vector<int>{2});
  EXPECT_EQ(queue.Take(0, 8, 1), std::vector<int>{9});
  EXPECT_TRUE(queue.empty());
  EXPECT_TRUE(queue.Take(0, 8, 1).empty());
}

TEST(WorkQueue, BatchesShrinkAsTheQueueEmpties) {
  WorkQueue queue;
  queue.Begin(std::vector<int>(90, -1), 2);
  EXPECT_EQ(queue.Take(0, 8, 2).size(), 8u);  // 90 / 4 > 8
  EXPECT_EQ(queue.Take(0, 100, 2).size(), 20u);
  EXPECT_EQ(queue.Take(1, 100, 2).size(), 15u);
}

TEST(Requester, AWorkerThatNeverAnswersIsPingedOncePerIntervalAndNeverUsed) {
  Requester requester(RequesterTimes{});
  int pings = 0;
  for (int ms = 0; ms < 10000; ms += 5) {
    if (requester.WantsPing(At(ms))) {
      ++pings;
      requester.Pinged(At(ms), true);
    }
    EXPECT_FALSE(requester.HasRoom());
  }
  EXPECT_EQ(pings, 40);  // a 250 ms window each
  EXPECT_FALSE(requester.live());
}

TEST(Requester, APingThatCannotGoIsTriedAgainSoon) {
  Requester requester(RequesterTimes{});
  ASSERT_TRUE(requester.WantsPing(At(0)));
  requester.Pinged(At(0), false);
  EXPECT_FALSE(requester.WantsPing(At(5)));
  EXPECT_TRUE(requester.WantsPing(At(10)));
}

TEST(Requester, AHelperAnsweringJustUnderTheTimeoutIsInTime) {
  Requester requester = Live();
  requester.Sent({3, 4}, 11, At(100));
  EXPECT_FALSE(requester.Expired(At(2099)));
  const Requester::Answer answer = requester.OnReply(Reply(11, 5, {4, 3}), 5);
  ASSERT_EQ(answer.verdict, Requester::Verdict::kAccept);
  requester.Completed(*answer.request);
  EXPECT_FALSE(requester.Expired(At(5000)));
  EXPECT_TRUE(requester.live());
}

TEST(Requester, BusyForARequestInFlightIsBusyAndForAnyOtherIgnored) {
  Requester requester = Live();
  requester.Sent({3, 4}, 11, At(100));
  wire::Envelope busy;
  busy.mutable_busy()->set_request(12);
  EXPECT_EQ(requester.OnReply(busy, 5).verdict, Requester::Verdict::kIgnore);
  busy.mutable_busy()->set_request(11);
  const Requester::Answer answer = requester.OnReply(busy, 5);
  ASSERT_EQ(answer.verdict, Requester::Verdict::kBusy);
  EXPECT_EQ(answer.request->slots, (std::vector<int>{3, 4}));
  EXPECT_EQ(requester.Fail(At(101)), (std::vector<int>{3, 4})) << "the slots go elsewhere";
  EXPECT_FALSE(requester.live());
}

TEST(Requester, AtTheTimeoutItFailsAndTheLateReplyIsIgnored) {
  Requester requester = Live();
  requester.Sent({3}, 11, At(100));
  requester.Sent({5, 6}, 12, At(150));
  EXPECT_EQ(requester.NextTimer(), At(2100));
  ASSERT_TRUE(requester.Expired(At(2100)));
  std::vector<int> back = requester.Fail(At(2100));
  EXPECT_EQ(back, (std::vector<int>{3, 5, 6}));
  EXPECT_EQ(requester.OnReply(Reply(11, 5, {3}), 5).verdict, Requester::Verdict::kIgnore);
  // Back-off: the first failure in a row waits one interval, then pings; each failure doubles.
  EXPECT_FALSE(requester.WantsPing(At(2300)));
  EXPECT_TRUE(requester.WantsPing(At(2350)));
  requester.Pinged(At(2350), true);
  ASSERT_TRUE(requester.OnPong());
  requester.Sent({3}, 13, At(2400));
  requester.Fail(At(2500));
  EXPECT_FALSE(requester.WantsPing(At(2999)));
  EXPECT_TRUE(requester.WantsPing(At(3000)));
}

TEST(Requester, DuplicatedAndReorderedRepliesAreTakenOnce) {
  Requester requester = Live();
  requester.Sent({1}, 21, At(0));
  requester.Sent({2}, 22, At(1));
  const Requester::Answer second = requester.OnReply(Reply(22, 9, {2}), 9);
  ASSERT_EQ(second.verdict, Requester::Verdict::kAccept);
  requester.Completed(*second.request);
  EXPECT_EQ(requester.OnReply(Reply(22, 9, {2}), 9).verdict, Requester::Verdict::kIgnore);
  const Requester::Answer first = requester.OnReply(Reply(21, 9, {1}), 9);
  ASSERT_EQ(first.verdict, Requester::Verdict::kAccept);
  requester.Completed(*first.request);
  EXPECT_TRUE(requester.in_flight().empty());
  EXPECT_EQ(requester.OnReply(Reply(0, 9, {1}), 9).verdict, Requester::Verdict::kIgnore);
}

TEST(Requester, ARepliesForAnotherStepOrOtherParticlesFailTheWorker) {
  const std::uint64_t last = ~std::uint64_t{0};
  for (const wire::Envelope& wrong :
       {Reply(31, last - 1, {1, 2}), Reply(31, 0, {1, 2}), Reply(31, last, {1}),
        Reply(31, last, {1, 1}), Reply(31, last, {1, 3})}) {
    Requester requester = Live();
    requester.Sent({1, 2}, 31, At(0));
    EXPECT_EQ(requester.OnReply(wrong, last).verdict, Requester::Verdict::kFail)
        << wrong.ShortDebugString();
  }
  Requester requester = Live();
  requester.Sent({1, 2}, 31, At(0));
  EXPECT_EQ(requester.OnReply(Reply(31, last, {2, 1}), last).verdict, Requester::Verdict::kAccept);
}

// The bounded missing-patches rule: the named patches twice, then everything, then failure. A
// transfer that asks again and again (larger than the worker's cache) ends in at most 4 answers.
TEST(Requester, MissingPatchesAreSentTwiceThenEverythingThenTheWorkerHasFailed) {
  Requester requester = Live();
  requester.Sent({1}, 41, At(0));
  std::vector<Retry> seen;
  std::uint64_t id = 41;
  for (int round = 0; round < 10; ++round) {
    const Requester::Answer answer = requester.OnReply(Missing(id), 0);
    if (answer.verdict == Requester::Verdict::kFail) break;
    ASSERT_EQ(answer.verdict, Requester::Verdict::kResend);
    seen.push_back(answer.retry);
    requester.Resent(*answer.request, ++id, At(round));
  }
  EXPECT_EQ(seen, (std::vector<Retry>{Retry::kNamed, Retry::kNamed, Retry::kEverything}));
}

TEST(Requester, ALiveWorkerSentNothingForAHeartbeatIntervalIsPinged) {
  Requester requester = Live();  // pinged at 0
  EXPECT_FALSE(requester.WantsPing(At(999)));
  EXPECT_EQ(requester.NextTimer(), At(1000));
  ASSERT_TRUE(requester.WantsPing(At(1000)));
  requester.Pinged(At(1000), true);
  EXPECT_FALSE(requester.WantsPing(At(1500)));
  requester.Sent({1}, 5, At(1500));  // work is hearing from us too
  EXPECT_FALSE(requester.WantsPing(At(2499))) << "in flight: its timeout, no heartbeat";
  EXPECT_EQ(requester.NextTimer(), At(3500));
  requester.Completed(requester.in_flight().front());
  EXPECT_EQ(requester.NextTimer(), At(2500));
  EXPECT_FALSE(requester.WantsPing(At(2499)));
  EXPECT_TRUE(requester.WantsPing(At(2500)));
  EXPECT_TRUE(requester.live()) << "a heartbeat is no probe";

  RequesterTimes never;
  never.heartbeat = milliseconds(0);
  Requester quiet(never);
  quiet.Pinged(At(0), true);
  ASSERT_TRUE(quiet.OnPong());
  EXPECT_FALSE(quiet.WantsPing(At(100000)));
}

}  // namespace
}  // namespace dgmap::transport
