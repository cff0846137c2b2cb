#include "realtime/background_jobs.h"

#include <gtest/gtest.h>

#include <pthread.h>
#include <sched.h>

#include <atomic>
#include <future>
#include <stdexcept>

namespace dgmap::realtime {
namespace {

TEST(BackgroundJobs, AJobRunsWhileTheCallerGoesOnAndWaitReturnsWhenAllAreDone) {
  BackgroundJobs jobs;
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::atomic<int> done{0};
  // Each job blocks until the caller releases it: had Run run them in place, this would hang.
  for (int i = 0; i < 3; ++i) jobs.Run([released, &done] {
      released.wait();
      ++done;
    });
  EXPECT_EQ(jobs.running(), 3u);
  EXPECT_EQ(done.load(), 0);
  release.set_value();
  jobs.Wait();
  EXPECT_EQ(done.load(), 3);
  EXPECT_EQ(jobs.running(), 0u);
}

TEST(BackgroundJobs, WaitRethrowsTheFirstFailureAfterEveryJobEnded) {
  BackgroundJobs jobs;
  std::atomic<int> finished{0};
  jobs.Run([] { throw std::runtime_error("first"); });
  jobs.Run([&finished] { ++finished; });
  try {
    jobs.Wait();
    FAIL() << "Wait did not rethrow";
  } catch (const std::runtime_error& error) {
    EXPECT_STREQ(error.what(), "first");
  }
  EXPECT_EQ(finished.load(), 1);
  EXPECT_EQ(jobs.running(), 0u);
  jobs.Wait();  // nothing left: returns at once
}

TEST(BackgroundJobs, JobsRunAtIdlePriorityUntilHurried) {
  BackgroundJobs jobs;
  std::promise<void> started, hurried;
  std::shared_future<void> go = started.get_future().share(), went = hurried.get_future().share();
  std::promise<int> before, after;
  std::future<int> policy_before = before.get_future(), policy_after = after.get_future();
  const auto policy = [] {
    int value = 0;
    sched_param param{};
    pthread_getschedparam(pthread_self(), &value, &param);
    return value;
  };
  jobs.Run([&] {
    go.wait();  // Run has set the policy by the time the caller lets the job go on
    before.set_value(policy());
    went.wait();
    after.set_value(policy());
  });
  started.set_value();
  EXPECT_EQ(policy_before.get(), SCHED_IDLE);
  jobs.Hurry();  // what Wait does first
  hurried.set_value();
  EXPECT_EQ(policy_after.get(), SCHED_OTHER);
  jobs.Wait();
}

}  // namespace
}  // namespace dgmap::realtime
