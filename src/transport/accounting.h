#pragma once
// Traffic and load figures of a distributed back end, for stats.json["distributed"]: bytes per
// message kind and per worker, particles and busy time per worker, each worker's CPU load sampled
// over the run (the paper's Table IV), and the counters of what happened (Counter). Thread-safe.

#include <array>
#include <cstdint>
#include <map>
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

  Accounting(std::string architecture, std::vector<std::string> member_names);

  void Sent(int member, std::string_view kind, std::size_t bytes);
  void Received(int member, std::string_view kind, std::size_t bytes);
  void Matched(int member, std::size_t particles, double busy_seconds);
  // A worker's cumulative CPU and wall clocks; the load between two samples at least 0.25 s apart
  // becomes one sample (percent of one core).
  void Load(int member, const wire::WorkerLoad& load);
  void Count(Counter counter, double amount = 1.0);
  double Get(Counter counter) const;

  nlohmann::json ToJson() const;
  static std::string_view Name(Counter counter);  // as in stats.json

 private:
  using Bytes = std::map<std::string, std::uint64_t, std::less<>>;
  struct Member {
    Bytes sent, received;
    std::uint64_t particles = 0;
    double busy_seconds = 0.0;
    bool has_clock = false;
    double last_cpu = 0.0, last_wall = 0.0;
    std::vector<double> load_samples;
  };
  Member& At(int member);

  std::string architecture_;
  std::vector<std::string> names_;
  mutable std::mutex mutex_;
  std::vector<Member> members_;
  Member local_;
  std::array<double, static_cast<std::size_t>(Counter::kCount)> counters_{};
};

}  // namespace dgmap::transport
