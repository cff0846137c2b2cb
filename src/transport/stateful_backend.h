#pragma once
// The Stateful architecture (paper, Section III-B.2). Every worker holds its share of the
// particles; the main robot keeps the Particle Container, a full copy of all particles. The
// protocol's decisions are the Coordinator's (stateful.h); this is the loop that drives it over a
// PUB link (SensorData, GoOn, IndexMessage), a PULL link (what workers push back) and one control
// link per worker, and that keeps the container.
//
// The container is brought up to date lazily: a reply only records (step, pose); the scan is
// registered into the container's map when the main robot must serve that particle (to another
// worker, to match it here, or for Map()), through the same pure function, so the container's map
// is bit for bit the worker's.

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "filter/matching_backend.h"
#include "transport/codec.h"

namespace dgmap::transport {

struct StatefulOptions {
  std::vector<std::string> endpoints;  // workers (tcp://HOST:PORT)
  int local_threads = 0;               // the main robot's own share (and who rescues)
  std::vector<int> split;  // particles per worker in endpoint order, the rest local; empty: auto
  std::chrono::milliseconds resend_after{150};   // silent this long: resend over the control link
  std::chrono::milliseconds timeout{2000};       // silent this long: the worker is dead
  std::chrono::milliseconds join_wait{1500};     // Start waits this long for workers to answer
  std::chrono::milliseconds ping_interval{250};  // absent and dead workers are pinged this often
  int rebalance_interval = 8;                    // steps between "auto" split decisions
  // The address workers connect back to; empty: the address they see our control messages from.
  std::string advertised_host;
  DecodeLimits limits;
};

class StatefulBackend final : public filter::MatchingBackend {
 public:
  // Throws std::invalid_argument for a split that does not fit the workers.
  explicit StatefulBackend(StatefulOptions options);
  ~StatefulBackend() override;

  // Throws std::invalid_argument for a split that hands out more than particle_count.
  void Start(int particle_count, const matching::MatcherOptions& matcher,
             const grid::GridOptions& grid) override;
  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& step, std::span<const filter::ParticleWork> work) override;
  void Resample(std::span<const int> parents) override;
  const grid::OccupancyGrid& Map(int slot) override;

  nlohmann::json AccountingJson() const;
  std::uint64_t run_id() const;
  // Where the recipient listens (the PULL link workers push to), on loopback.
  std::string ReplyEndpoint() const;
  // Particles per worker in the current split (endpoint order), and the main robot's own count.
  std::vector<int> Split() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dgmap::transport
