#pragma once
// The Stateful architecture (paper, Section III-B.2). Every worker holds its share of the
// particles; the main robot keeps the Particle Container, a full copy of all particles.
//
//   Start:     StartPackage to each worker, then the first IndexMessage → ResampleMessage →
//              Particles handshake hands out the (empty) maps.
//   each scan: SensorData (the scan and the predicted poses of the recipient's particles) on the
//              PUB socket; WorkReplies come back over PUSH-PULL to the recipient thread, which
//              records the result in the container; slots the main robot owns are matched by its
//              own threads.
//   after it:  GoOn, or after resampling (or a change of the split) the IndexMessage with parents
//              and owners; each worker answers with a ResampleMessage naming the slots it lacks and
//              gets them in a Particles message.
//
// The container is brought up to date lazily: a reply only records (step, pose); the scan is
// registered into the container's map when the main robot must serve that particle (to another
// worker, to rescue it, or for Map()). A worker that stays silent for `timeout` has its particles
// matched locally from the container; when it answers pings again it gets a new StartPackage
// (resynchronisation) and particles back. With split "auto" each member's throughput is measured
// and particles move between members to balance the load.

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "filter/matching_backend.h"
#include "transport/wire_codec.h"

namespace dgmap::transport {

struct StatefulOptions {
  std::vector<std::string> endpoints;  // workers (tcp://HOST:PORT)
  int local_threads = 0;               // the main robot's own share (and who rescues)
  // "auto", or particles per worker in endpoint order ("10,10,10"); what is left is local.
  std::string split = "auto";
  std::chrono::milliseconds resend_after{150};   // silent this long: resend over the control socket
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
  explicit StatefulBackend(StatefulOptions options);
  ~StatefulBackend() override;

  void Start(int particle_count, const matching::MatcherOptions& matcher,
             const grid::GridOptions& grid) override;
  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& step, std::span<const filter::ParticleWork> work) override;
  void Resample(std::span<const int> parents) override;
  const grid::OccupancyGrid& Map(int slot) override;

  nlohmann::json AccountingJson() const;
  std::uint64_t run_id() const;
  // Where the recipient listens (the PULL socket workers push to), on loopback; after Start.
  std::string ReplyEndpoint() const;
  // Particles per member in the current split (endpoint order), and the main robot's own count.
  std::vector<int> Split() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Parses --split: "auto" → empty; "10,10,10" → {10, 10, 10}. Throws std::invalid_argument.
std::vector<int> ParseSplit(const std::string& split);

}  // namespace dgmap::transport
