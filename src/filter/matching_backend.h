#pragma once
// Where the per-particle work runs. The filter (the main robot's serial part) keeps poses, weights
// and the trajectory tree; a MatchingBackend keeps the particle maps and does, for every particle,
// the scan match, the weight and the map update. In-process, local threads, Stateless and Stateful
// back ends implement this one interface and are checked by one shared test suite.

#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "geometry/pose.h"
#include "grid/occupancy_grid.h"
#include "matching/scan_matcher.h"

namespace dgmap::filter {

// One processed scan (the protocol's unit of work).
struct ScanStep {
  std::uint64_t sequence = 0;  // 0, 1, 2, … over processed scans
  const geometry::LaserScan* scan = nullptr;
  const matching::PreparedScan* prepared = nullptr;
  bool match = true;  // false for the first scan, which is only registered
};

// What the filter gives for one particle slot.
struct ParticleWork {
  geometry::Pose2 predicted;        // the pose after the motion model
  matching::ProposalNoise noise{};  // standard normals for the improved proposal
};

class MatchingBackend {
 public:
  virtual ~MatchingBackend() = default;

  // The StartPackage: sets the particle count and options, and empties every map.
  virtual void Start(int particle_count, const matching::MatcherOptions& matcher,
                     const grid::GridOptions& grid) = 0;

  // Steps 3 and 6 for every slot i: matches work[i] against map i (unless step.match is false,
  // when the result is the predicted pose with zero log-likelihood), then registers the scan into
  // map i at the resulting pose. Registering before resampling gives the same maps as GMapping's
  // order (resample, then register), since a resampled particle copies its parent's pose too.
  virtual std::vector<matching::MatchResult> ProcessParticles(const ScanStep& step,
                                                              std::span<const ParticleWork> work) = 0;

  // Step 5: after this call slot i holds a copy of what slot parents[i] held. Called after every
  // step; parents is the identity when the filter did not resample (the "go-on" message).
  virtual void Resample(std::span<const int> parents) = 0;

  // The map of a slot (for outputs and tests; a back end may have to fetch it first).
  virtual const grid::OccupancyGrid& Map(int slot) = 0;

  // Calls body(i) once for every i in [0, count) and returns when all are done: the main robot's
  // other matching (the scans between updates), on this back end's local threads if it has any,
  // else here in order. body must not throw and must only write what index i owns.
  virtual void ForEach(std::size_t count, const std::function<void(std::size_t)>& body) {
    for (std::size_t i = 0; i < count; ++i) body(i);
  }

  // After the last step, when only outputs follow (they come from the scans along the best
  // trajectory, not from the particle maps): a back end that holds the maps in this process frees
  // them, so that the output map reuses their memory instead of adding to the peak. Map() must not
  // be called afterwards.
  virtual void ReleaseMaps() {}

  // Runs job where it does not hold up the steps: the main robot's work that no step waits for
  // (the scans between updates). By default at once, here, with this back end's ForEach; a back
  // end whose ProcessParticles waits for other computers runs it meanwhile on a thread of its own,
  // at idle priority, with a ForEach in that thread, so that the main robot's CPU does that work
  // while its helpers match and never delays a step with it. Jobs may run concurrently with each
  // other and with the steps. WaitBackground returns when every job given so far is done, and
  // rethrows what one threw.
  using ForEachBody = std::function<void(std::size_t)>;
  using ForEachFunction = std::function<void(std::size_t, const ForEachBody&)>;
  virtual void Background(std::function<void(const ForEachFunction&)> job) {
    job([this](std::size_t count, const ForEachBody& body) { ForEach(count, body); });
  }
  virtual void WaitBackground() {}
  // Background jobs run beside the caller on this computer's own threads, at normal priority, so
  // that the caller may give it work it soon waits for (SlamSession::Announce); false where a job
  // runs at once, here (the default) or at idle priority.
  virtual bool ConcurrentBackground() const { return false; }
};

// The pure per-particle function every back end runs: match (if asked) and register.
matching::MatchResult ProcessParticle(grid::OccupancyGrid& map, const ScanStep& step,
                                      const ParticleWork& work, const matching::MatcherOptions& options);

// The classical mode: one thread, maps in this process.
class InProcessBackend final : public MatchingBackend {
 public:
  void Start(int particle_count, const matching::MatcherOptions& matcher,
             const grid::GridOptions& grid) override;
  std::vector<matching::MatchResult> ProcessParticles(const ScanStep& step,
                                                      std::span<const ParticleWork> work) override;
  void Resample(std::span<const int> parents) override;
  const grid::OccupancyGrid& Map(int slot) override { return maps_[static_cast<std::size_t>(slot)]; }
  void ReleaseMaps() override { maps_ = {}; }

 protected:
  matching::MatcherOptions matcher_;
  std::vector<grid::OccupancyGrid> maps_;
};

// Applies a resampling to a vector of per-slot values: out[i] = in[parents[i]].
template <typename T>
void ApplyParents(std::vector<T>& values, std::span<const int> parents) {
  bool identity = true;
  for (std::size_t i = 0; i < parents.size(); ++i) identity = identity && parents[i] == static_cast<int>(i);
  if (identity) return;
  std::vector<T> resampled;
  resampled.reserve(parents.size());
  for (int parent : parents) resampled.push_back(values[static_cast<std::size_t>(parent)]);
  values = std::move(resampled);
}

}  // namespace dgmap::filter
