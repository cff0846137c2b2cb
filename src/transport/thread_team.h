#pragma once
// A fixed team of threads that runs one parallel loop at a time. The calling thread takes part,
// so a team of T uses T - 1 extra threads and T = 1 runs the loop inline.

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace dgmap::transport {

class ThreadTeam {
 public:
  // threads <= 0: one per hardware thread.
  explicit ThreadTeam(int threads);
  ~ThreadTeam();
  ThreadTeam(const ThreadTeam&) = delete;
  ThreadTeam& operator=(const ThreadTeam&) = delete;

  int size() const { return static_cast<int>(helpers_.size()) + 1; }

  // Calls body(i) for every i in [0, count), each index once, spread over the team; returns when
  // all are done. body must not throw.
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body);

 private:
  void HelperLoop();
  void Drain();

  std::vector<std::thread> helpers_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::condition_variable done_;
  const std::function<void(std::size_t)>* body_ = nullptr;
  std::size_t count_ = 0;
  std::atomic<std::size_t> next_{0};
  std::uint64_t generation_ = 0;
  int busy_helpers_ = 0;
  bool stopping_ = false;
};

// A few threads that run posted tasks in the background (the Stateful back end's local share and
// rescues, which must not block the thread that watches the workers).
class TaskPool {
 public:
  explicit TaskPool(int threads);
  ~TaskPool();
  TaskPool(const TaskPool&) = delete;
  TaskPool& operator=(const TaskPool&) = delete;

  void Post(std::function<void()> task);

 private:
  std::vector<std::thread> threads_;
  std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<std::function<void()>> tasks_;
  bool stopping_ = false;
};

}  // namespace dgmap::transport
