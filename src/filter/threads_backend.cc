#include "filter/threads_backend.h"

#include <cassert>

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

void ThreadsBackend::Resample(std::span<const int> parents) { ApplyParents(maps_, parents); }

}  // namespace dgmap::filter
