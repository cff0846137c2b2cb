#pragma once
// The process's matching threads: the main robot's (the threads back end, the local share of the
// distributed ones) and a worker's. Posted tasks wait in one queue for the pool's threads, or for
// a thread that calls RunOne or ForEach: a pool of 0 threads runs tasks only there (a worker with
// one thread matches on its I/O thread, between polls).

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace dgmap::filter {

class ThreadPool {
 public:
  explicit ThreadPool(int threads);
  ~ThreadPool();  // drops what is queued, waits for what runs
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int threads() const { return static_cast<int>(threads_.size()); }
  static int HardwareThreads();

  void Post(std::function<void()> task);
  // Queues task ahead of every queued one (a ForEach's helpers: a step waits for them, while the
  // background jobs queued before them wait for nobody yet).
  void PostFirst(std::function<void()> task);
  bool RunOne();  // runs a queued task on this thread, if there is one
  // Calls body(i) once for every i in [0, count) on the pool and this thread; body must not throw.
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body);

 private:
  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<std::function<void()>> tasks_;
  bool stopping_ = false;
};

}  // namespace dgmap::filter
