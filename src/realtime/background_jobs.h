#pragma once
// Work that no one waits for yet, on threads of their own at idle priority (SCHED_IDLE): the main
// robot's between-update matching while a step's particles are out at its helpers. A computer
// whose CPU is a small share (a robot's cgroup quota) then spends its idle time on it and never
// delays a step with it. Whoever waits needs the jobs now, so Wait first puts them back to normal
// priority: an idle thread on a loaded computer would otherwise hold the waiter up indefinitely.
// Header-only and C++17, like the rest of this layer.

#include <pthread.h>
#include <sched.h>

#include <deque>
#include <exception>
#include <functional>
#include <thread>
#include <utility>

namespace dgmap::realtime {

class BackgroundJobs {
 public:
  BackgroundJobs() = default;
  BackgroundJobs(const BackgroundJobs&) = delete;
  BackgroundJobs& operator=(const BackgroundJobs&) = delete;
  ~BackgroundJobs() {
    try {
      Wait();
    } catch (...) {
      // Too late for a job's failure: whoever gave it has not waited for it.
    }
  }

  // Starts job now, on a thread of its own at idle priority (best effort: without the right to
  // set it, at the caller's).
  void Run(std::function<void()> job) {
    Job& added = jobs_.emplace_back();
    added.thread = std::thread([job = std::move(job), error = &added.error] {
      try {
        job();
      } catch (...) {
        *error = std::current_exception();
      }
    });
    sched_param idle{};
    pthread_setschedparam(added.thread.native_handle(), SCHED_IDLE, &idle);
  }

  // Puts every job started so far back to normal priority.
  void Hurry() {
    for (Job& job : jobs_) {
      sched_param normal{};
      pthread_setschedparam(job.thread.native_handle(), SCHED_OTHER, &normal);
    }
  }

  // Returns when every job started so far is done (hurried first); rethrows the first failure
  // among them.
  void Wait() {
    Hurry();
    std::exception_ptr error;
    for (; !jobs_.empty(); jobs_.pop_front()) {
      jobs_.front().thread.join();
      if (!error) error = jobs_.front().error;
    }
    if (error) std::rethrow_exception(error);
  }

  std::size_t running() const { return jobs_.size(); }  // started and not waited for

 private:
  struct Job {
    std::thread thread;
    std::exception_ptr error;  // written by the thread, read after it is joined
  };
  std::deque<Job> jobs_;  // a deque: a thread holds a pointer to its Job
};

}  // namespace dgmap::realtime
