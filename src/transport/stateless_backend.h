#pragma once
// The Stateless architecture (paper, Section III-B.1): a work queue of particle slots, one
// requester per remote worker and local threads. A requester sends a WorkPackage (the particle's
// map, pose, the scan and the matcher options) and waits for the WorkReply (pose, weight and the
// changed map cells); on a timeout or a broken worker its slots go back for another executor.
// Faster executors simply take more slots. The decisions are in stateless.h; this is the loop.
//
// Beyond the paper: a worker keeps the patches it has seen, so a WorkPackage names every patch but
// carries only those the worker lacks (patch_sync.h), or just names the map the worker made for
// the slot at its last step; each executor first takes the particles whose parents it matched.

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "filter/matching_backend.h"
#include "transport/codec.h"

namespace dgmap::transport {

struct StatelessOptions {
  std::vector<std::string> endpoints;  // workers (tcp://HOST:PORT)
  int local_threads = 0;               // executors that match in this process (shared memory)
  std::chrono::milliseconds request_timeout{2000};
  std::chrono::milliseconds retry_interval{250};  // a silent worker is pinged this often
  // How long Start waits for the workers to answer a first ping (later ones join when they answer).
  std::chrono::milliseconds join_wait{1500};
  int pipeline_depth = 2;  // requests a requester keeps at its worker
  // Particles per WorkPackage at most (0: from N and the number of workers, 1 to 8).
  int batch = 0;
  // Changes from replies a map may gather before they are applied to its patches here.
  std::size_t pending_changes = 400;
  DecodeLimits limits;
  // Every n-th WorkPackage also measures what the whole map would cost compressed (accounting).
  int full_map_sample_every = 128;
};

class StatelessBackend final : public filter::MatchingBackend {
 public:
  explicit StatelessBackend(StatelessOptions options);
  ~StatelessBackend() override;

  void Start(int particle_count, const matching::MatcherOptions& matcher,
             const grid::GridOptions& grid) override;
  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& step, std::span<const filter::ParticleWork> work) override;
  void Resample(std::span<const int> parents) override;
  const grid::OccupancyGrid& Map(int slot) override;

  nlohmann::json AccountingJson() const;
  std::uint64_t run_id() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dgmap::transport
