#include "transport/thread_pool.h"

#include <algorithm>
#include <atomic>

namespace dgmap::transport {

ThreadPool::ThreadPool(int threads) {
  for (int i = 0; i < threads; ++i)
    threads_.emplace_back([this] {
      std::unique_lock lock(mutex_);
      for (;;) {
        ready_.wait(lock, [this] { return stopping_ || !tasks_.empty(); });
        if (stopping_) return;
        std::function<void()> task = Take();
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
    tasks_.clear();  // what has not started is dropped; what runs is waited for
  }
  ready_.notify_all();
  for (std::thread& thread : threads_) thread.join();
}

std::function<void()> ThreadPool::Take() {
  std::function<void()> task = std::move(tasks_.front());
  tasks_.pop_front();
  return task;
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
  std::function<void()> task = Take();
  lock.unlock();
  task();
  return true;
}

void ThreadPool::ForEach(std::size_t count, const std::function<void(std::size_t)>& body) {
  std::atomic<std::size_t> next{0};
  auto drain = [&] {
    for (std::size_t i = next.fetch_add(1); i < count; i = next.fetch_add(1)) body(i);
  };
  const std::size_t helpers = std::min(threads_.size(), count > 0 ? count - 1 : 0);
  std::mutex mutex;
  std::condition_variable finished;
  std::size_t running = helpers;
  for (std::size_t h = 0; h < helpers; ++h)
    Post([&] {
      drain();
      std::lock_guard lock(mutex);
      if (--running == 0) finished.notify_one();
    });
  drain();
  // A helper still queued (the pool is busy with other tasks) is run here rather than waited for.
  while (RunOne()) {
  }
  std::unique_lock lock(mutex);
  finished.wait(lock, [&] { return running == 0; });
}

int ThreadPool::HardwareThreads() {
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

}  // namespace dgmap::transport
