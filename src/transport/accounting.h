#pragma once
// Traffic and load figures of a distributed back end, for stats.json["distributed"]: bytes per
// message type and per worker, particles and busy time per worker, each worker's CPU load sampled
// over the run (the paper's Table IV), and named counters (timeouts, handshakes, transfers, …).
// Thread-safe: requester and recipient threads count as they go.

#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "transport/messages.h"

namespace dgmap::transport {

class Accounting {
 public:
  static constexpr int kLocal = -1;  // the main robot's own threads

  Accounting(std::string architecture, std::vector<std::string> member_names);

  void Sent(int member, std::string_view type, std::size_t bytes);
  void Received(int member, std::string_view type, std::size_t bytes);
  void Matched(int member, std::size_t particles, double busy_seconds);
  // A worker's cumulative CPU and wall clocks; the load between two samples at least 0.25 s apart
  // becomes one sample (percent of one core).
  void Load(int member, const WorkerLoad& load);
  void Count(std::string_view counter, double amount = 1.0);

  std::uint64_t bytes_sent() const;
  std::uint64_t bytes_received() const;
  nlohmann::json ToJson() const;

 private:
  struct Member {
    std::map<std::string, std::uint64_t, std::less<>> sent, received;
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
  std::map<std::string, double, std::less<>> counters_;
};

}  // namespace dgmap::transport
