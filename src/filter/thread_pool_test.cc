#include "filter/thread_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <stdexcept>
#include <thread>
#include <vector>

#include "filter/threads_backend.h"

namespace dgmap::filter {
namespace {

// A ForEach while the pool's thread is busy and another task waits in the queue: every index runs
// once, here, and the queued task is neither run here nor waited for (a step must not wait behind
// a background job); it runs on the pool once its thread is free.
TEST(ThreadPool, ForEachNeitherRunsNorWaitsForOtherQueuedTasks) {
  ThreadPool pool(1);
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::promise<void> started;
  pool.Post([&] {
    started.set_value();
    released.wait();
  });
  started.get_future().wait();
  std::atomic<bool> queued_ran{false};
  pool.Post([&] { queued_ran = true; });
  std::vector<int> counts(200, 0);
  pool.ForEach(counts.size(), [&](std::size_t i) { ++counts[i]; });
  for (int count : counts) EXPECT_EQ(count, 1);
  EXPECT_FALSE(queued_ran);
  release.set_value();
  for (int spins = 0; spins < 2000 && !queued_ran; ++spins)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_TRUE(queued_ran);
}

// The threads back end runs a background job beside its caller (the job here needs the caller to
// go on before it can end), and WaitBackground waits for it and rethrows a job's failure.
TEST(ThreadsBackend, BackgroundJobsRunBesideTheCallerAndWaitRethrows) {
  ThreadsBackend backend(2);
  ASSERT_TRUE(backend.ConcurrentBackground());
  std::promise<void> go_on;
  std::shared_future<void> gone_on = go_on.get_future().share();
  std::atomic<std::size_t> sum{0};
  backend.Background([&](const MatchingBackend::ForEachFunction& for_each) {
    gone_on.wait();
    for_each(10, [&](std::size_t i) { sum += i; });
  });
  go_on.set_value();  // reached only because Background returned before its job ended
  backend.WaitBackground();
  EXPECT_EQ(sum, 45u);
  backend.Background(
      [](const MatchingBackend::ForEachFunction&) { throw std::runtime_error("job failed"); });
  EXPECT_THROW(backend.WaitBackground(), std::runtime_error);
  backend.WaitBackground();  // the failure was reported once
  EXPECT_FALSE(ThreadsBackend(1).ConcurrentBackground());
}

}  // namespace
}  // namespace dgmap::filter
