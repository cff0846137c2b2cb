#pragma once
// The process's matching threads: the main robot's (the threads back end, the local share of the
// distributed ones) and a worker's. Tasks posted wait in one queue; the pool's own threads take
// them, and so does a thread that calls RunOne or ForEach. A pool of 0 threads runs nothing by
// itself: its owner runs the tasks between other work (a worker with one thread matches on its
// I/O thread).

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace dgmap::transport {

class ThreadPool {
 public:
  explicit ThreadPool(int threads);
  ~ThreadPool();  // drops what is queued, waits for what runs
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int threads() const { return static_cast<int>(threads_.size()); }

  void Post(std::function<void()> task);
  // Runs one queued task on the calling thread, if there is one.
  bool RunOne();
  // Calls body(i) for every i in [0, count), each once, on the pool and the calling thread;
  // returns when all are done. body must not throw.
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body);

  // One thread per hardware thread.
  static int HardwareThreads();

 private:
  std::function<void()> Take();  // with the mutex held

  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<std::function<void()>> tasks_;
  bool stopping_ = false;
};

}  // namespace dgmap::transport
