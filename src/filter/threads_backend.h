#pragma once
// The local-threads back end: the particle maps stay in this process and the per-particle work
// is spread over a team of threads. Each slot's map is written by one thread only, and patches
// shared between maps are copied before writing (copy-on-write), so no locks are needed and the
// results are those of InProcessBackend bit for bit.

#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <vector>

#include "filter/matching_backend.h"
#include "filter/thread_pool.h"

namespace dgmap::filter {

class ThreadsBackend final : public MatchingBackend {
 public:
  // threads <= 0: one per hardware thread (the calling thread is one of them).
  explicit ThreadsBackend(int threads);

  void Start(int particle_count, const matching::MatcherOptions& matcher,
             const grid::GridOptions& grid) override;
  std::vector<matching::MatchResult> ProcessParticles(const ScanStep& step,
                                                      std::span<const ParticleWork> work) override;
  void Resample(std::span<const int> parents) override;
  const grid::OccupancyGrid& Map(int slot) override {
    return maps_[static_cast<std::size_t>(slot)];
  }
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body) override {
    pool_.ForEach(count, body);
  }
  void ReleaseMaps() override { maps_ = {}; }
  // With helper threads, a job goes to the pool's queue and runs beside the steps: the pool's
  // threads take it when they are free, and a step's ForEach balances around it (its indexes go to
  // whichever thread is free). Without, at once, here.
  void Background(std::function<void(const ForEachFunction&)> job) override;
  void WaitBackground() override;
  bool ConcurrentBackground() const override { return pool_.threads() > 0; }

  int threads() const { return pool_.threads() + 1; }

 private:
  matching::MatcherOptions matcher_;
  std::vector<grid::OccupancyGrid> maps_;
  std::mutex background_mutex_;
  std::condition_variable background_done_;
  std::size_t background_pending_ = 0;  // given to Background, not finished
  std::exception_ptr background_error_;  // the first job's failure, until WaitBackground
  ThreadPool pool_;  // last: its threads end before what their tasks use
};

}  // namespace dgmap::filter
