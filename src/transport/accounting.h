#pragma once
// Traffic and load figures of a distributed back end, for stats.json["distributed"]: bytes per
// message kind and per worker, particles and busy time per worker, each worker's CPU load sampled
// over the run (the paper's Table IV), and the counters of what happened. Thread-safe.

#include <array>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "transport/wire.pb.h"

namespace dgmap::transport {

enum class Counter {
  kWorkerJoins,
  kWorkerFailures,  // Stateless: a worker timed out or broke; its particles went elsewhere
  kWorkerDeaths,    // Stateful: a worker was declared dead; its particles are matched here
  kWorkerBusy,      // a worker answered Busy (its budgets are used up): matched elsewhere
  kWorkPackages,
  kPatchesSent,
  kMissingPatchRounds,
  kBaseMapsRefused,
  kFullMapSamples,
  kFullMapSampleBytes,
  kNetworkWaitSeconds,
  kStepWaitSeconds,
  kRawScanAndParticleBytes,
  kStaleMessages,
  kLazyRegistrations,
  kRescuedParticles,
  kRecoveries,
  kSensorResends,
  kSyncResends,
  kRebalances,
  kSplitHandshakes,
  kResamplingHandshakes,
  kParticlesTransferred,
  kPatchesTransferred,
  kFullParticleTransfers,
  kCount
};

class Accounting {
 public:
  static constexpr int kLocal = -1;  // the main robot's own threads

  Accounting(std::string architecture, const std::vector<std::string>& member_names);

  void Sent(int member, std::string_view kind, std::size_t bytes);
  void Received(int member, std::string_view kind, std::size_t bytes);
  void Matched(int member, std::size_t particles, double busy_seconds);
  // A worker's cumulative CPU and wall clocks; the load between two samples at least 0.25 s apart
  // becomes one sample (percent of one core).
  void Load(int member, const wire::WorkerLoad& load);
  void Count(Counter counter, double amount = 1.0);
  double Get(Counter counter) const;
  nlohmann::json ToJson() const;

 private:
  struct Clock {
    bool known = false;
    double cpu = 0.0, wall = 0.0;
    std::vector<double> samples;
  };
  nlohmann::json& At(int member);  // a worker's figures, or the main robot's

  mutable std::mutex mutex_;
  nlohmann::json json_;
  std::vector<Clock> clocks_;
  std::array<double, static_cast<std::size_t>(Counter::kCount)> counters_{};
};

}  // namespace dgmap::transport
