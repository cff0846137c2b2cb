#include "filter/thread_pool.h"

#include <algorithm>
#include <atomic>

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
  std::atomic<std::size_t> next{0};
  auto drain = [&] {
    for (std::size_t i = next++; i < count; i = next++) body(i);
  };
  std::mutex mutex;
  std::condition_variable finished;
  std::size_t helping = std::min(threads_.size(), count > 0 ? count - 1 : 0);
  for (std::size_t h = helping; h > 0; --h)
    Post([&] {
      drain();
      std::lock_guard lock(mutex);  // (held while notifying: the waiter may end right after)
      if (--helping == 0) finished.notify_one();
    });
  drain();
  while (RunOne()) {  // helpers still queued (the pool is busy elsewhere) run here
  }
  std::unique_lock lock(mutex);
  finished.wait(lock, [&] { return helping == 0; });
}

}  // namespace dgmap::filter
