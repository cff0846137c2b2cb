#include "filter/threads_backend.h"

#include <cassert>
#include <chrono>
#include <utility>

namespace dgmap::filter {

ThreadsBackend::ThreadsBackend(int threads)
    : pool_((threads > 0 ? threads : ThreadPool::HardwareThreads()) - 1) {}

void ThreadsBackend::Start(int particle_count, const matching::MatcherOptions& matcher,
                           const grid::GridOptions& grid) {
  matcher_ = matcher;
  maps_.assign(static_cast<std::size_t>(particle_count), grid::OccupancyGrid(grid));
}

std::vector<matching::MatchResult> ThreadsBackend::ProcessParticles(
    const ScanStep& step, std::span<const ParticleWork> work) {
  assert(work.size() == maps_.size());
  std::vector<matching::MatchResult> results(work.size());
  pool_.ForEach(work.size(), [&](std::size_t i) {
    results[i] = ProcessParticle(maps_[i], step, work[i], matcher_);
  });
  return results;
}

void ThreadsBackend::Background(std::function<void(const ForEachFunction&)> job) {
  if (pool_.threads() == 0) return MatchingBackend::Background(std::move(job));
  {
    std::lock_guard lock(background_mutex_);
    ++background_pending_;
  }
  pool_.Post([this, job = std::move(job)] {
    std::exception_ptr error;
    try {
      job([this](std::size_t count, const ForEachBody& body) { pool_.ForEach(count, body); });
    } catch (...) {
      error = std::current_exception();
    }
    // (held while notifying: the waiter may end right after)
    std::lock_guard lock(background_mutex_);
    if (error && !background_error_) background_error_ = error;
    if (--background_pending_ == 0) background_done_.notify_all();
  });
}

void ThreadsBackend::WaitBackground() {
  std::unique_lock lock(background_mutex_);
  while (background_pending_ > 0) {
    // Jobs still queued (the pool's threads are busy) run here; one that runs elsewhere is waited
    // for, a little at a time, as it may queue helpers for its ForEach.
    lock.unlock();
    const bool ran = pool_.RunOne();
    lock.lock();
    if (!ran)
      background_done_.wait_for(lock, std::chrono::microseconds(200),
                                [this] { return background_pending_ == 0; });
  }
  if (std::exception_ptr error = std::exchange(background_error_, nullptr))
    std::rethrow_exception(error);
}

void ThreadsBackend::Resample(std::span<const int> parents) { ApplyParents(maps_, parents); }

}  // namespace dgmap::filter
