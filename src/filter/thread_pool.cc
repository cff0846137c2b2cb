#include "filter/thread_pool.h"

#include <algorithm>
#include <atomic>
#include <memory>

namespace dgmap::filter {

ThreadPool::ThreadPool(int threads) {
  for (int i = 0; i < threads; ++i)
    threads_.emplace_back([this] {
      std::unique_lock lock(mutex_);
      for (;;) {
        ready_.wait(lock, [this] { return stopping_ || !tasks_.empty(); });
        if (stopping_) return;
        std::function<void()> task = std::move(tasks_.front());
        tasks_.pop_front();
        lock.unlock();
        task();
        lock.lock();
      }
    });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    tasks_.clear();
  }
  ready_.notify_all();
  for (std::thread& thread : threads_) thread.join();
}

int ThreadPool::HardwareThreads() {
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void ThreadPool::Post(std::function<void()> task) {
  {
    std::lock_guard lock(mutex_);
    tasks_.push_back(std::move(task));
  }
  ready_.notify_one();
}

void ThreadPool::PostFirst(std::function<void()> task) {
  {
    std::lock_guard lock(mutex_);
    tasks_.push_front(std::move(task));
  }
  ready_.notify_one();
}

bool ThreadPool::RunOne() {
  std::unique_lock lock(mutex_);
  if (tasks_.empty()) return false;
  std::function<void()> task = std::move(tasks_.front());
  tasks_.pop_front();
  lock.unlock();
  task();
  return true;
}

void ThreadPool::ForEach(std::size_t count, const std::function<void(std::size_t)>& body) {
  // Helpers that start after this thread has taken the last index (the pool was busy with other
  // tasks) return at once: this call never waits for, or runs, work that is not its own, so a long
  // task queued before its helpers (a background job) does not hold it up.
  struct Shared {
    std::atomic<std::size_t> next{0};
    std::mutex mutex;
    std::condition_variable finished;
    std::size_t active = 0;  // helpers inside drain
    bool closed = false;     // set once the caller's own drain is done
  };
  const auto shared = std::make_shared<Shared>();
  const std::function<void(std::size_t)>* const work = &body;
  const auto drain = [count, work](Shared& state) {
    for (std::size_t i = state.next++; i < count; i = state.next++) (*work)(i);
  };
  const std::size_t helpers = std::min(threads_.size(), count > 0 ? count - 1 : 0);
  for (std::size_t h = 0; h < helpers; ++h)
    PostFirst([shared, drain] {
      {
        std::lock_guard lock(shared->mutex);
        if (shared->closed) return;  // body may be gone: touch nothing but the shared state
        ++shared->active;
      }
      drain(*shared);
      // (held while notifying: the waiter may end right after)
      std::lock_guard lock(shared->mutex);
      if (--shared->active == 0) shared->finished.notify_one();
    });
  drain(*shared);
  std::unique_lock lock(shared->mutex);
  shared->closed = true;
  shared->finished.wait(lock, [&] { return shared->active == 0; });
}

}  // namespace dgmap::filter
