#include "filter/matching_backend.h"

#include <cassert>

namespace dgmap::filter {

matching::MatchResult ProcessParticle(grid::OccupancyGrid& map, const ScanStep& step,
                                      const ParticleWork& work, const matching::MatcherOptions& options) {
  matching::MatchResult result;
  if (step.match) {
    result = matching::MatchParticle(map, work.predicted, *step.prepared, options, work.noise);
  } else {
    result.pose = work.predicted;
  }
  matching::IntegrateScan(map, result.pose, *step.prepared);
  return result;
}

void InProcessBackend::Start(int particle_count, const matching::MatcherOptions& matcher,
                             const grid::GridOptions& grid) {
  matcher_ = matcher;
  maps_.assign(static_cast<std::size_t>(particle_count), grid::OccupancyGrid(grid));
}

std::vector<matching::MatchResult> InProcessBackend::ProcessParticles(const ScanStep& step,
                                                                      std::span<const ParticleWork> work) {
  assert(work.size() == maps_.size());
  std::vector<matching::MatchResult> results(work.size());
  for (std::size_t i = 0; i < work.size(); ++i) results[i] = ProcessParticle(maps_[i], step, work[i], matcher_);
  return results;
}

void InProcessBackend::Resample(std::span<const int> parents) { ApplyParents(maps_, parents); }

}  // namespace dgmap::filter
