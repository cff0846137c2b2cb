#include "transport/accounting.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace dgmap::transport {
namespace {

constexpr std::string_view kCounterNames[] = {"worker_joins",
                                              "worker_failures",
                                              "worker_deaths",
                                              "work_packages",
                                              "patches_sent",
                                              "missing_patch_rounds",
                                              "base_maps_refused",
                                              "full_map_samples",
                                              "full_map_sample_bytes",
                                              "network_wait_seconds",
                                              "step_wait_seconds",
                                              "raw_scan_and_particle_bytes",
                                              "stale_messages",
                                              "lazy_registrations",
                                              "rescued_particles",
                                              "recoveries",
                                              "sensor_resends",
                                              "sync_resends",
                                              "rebalances",
                                              "split_handshakes",
                                              "resampling_handshakes",
                                              "particles_transferred",
                                              "patches_transferred",
                                              "full_particle_transfers"};
static_assert(std::size(kCounterNames) == static_cast<std::size_t>(Counter::kCount));

std::uint64_t Sum(const std::map<std::string, std::uint64_t, std::less<>>& bytes) {
  std::uint64_t total = 0;
  for (const auto& [kind, n] : bytes) total += n;
  return total;
}

nlohmann::json LoadJson(const std::vector<double>& samples) {
  if (samples.empty()) return {{"samples", 0}};
  const double mean =
      std::accumulate(samples.begin(), samples.end(), 0.0) / static_cast<double>(samples.size());
  double variance = 0.0;
  for (double s : samples) variance += (s - mean) * (s - mean);
  variance /= static_cast<double>(samples.size());
  return {{"samples", samples.size()},
          {"mean_percent", mean},
          {"std_percent", std::sqrt(variance)},
          {"max_percent", *std::max_element(samples.begin(), samples.end())}};
}

void Add(std::map<std::string, std::uint64_t, std::less<>>& bytes, std::string_view kind,
         std::size_t n) {
  auto it = bytes.find(kind);
  if (it == bytes.end()) it = bytes.emplace(std::string(kind), 0).first;
  it->second += n;
}

}  // namespace

Accounting::Accounting(std::string architecture, std::vector<std::string> member_names)
    : architecture_(std::move(architecture)),
      names_(std::move(member_names)),
      members_(names_.size()) {}

std::string_view Accounting::Name(Counter counter) {
  return kCounterNames[static_cast<std::size_t>(counter)];
}

Accounting::Member& Accounting::At(int member) {
  if (member < 0 || member >= static_cast<int>(members_.size())) return local_;
  return members_[static_cast<std::size_t>(member)];
}

void Accounting::Sent(int member, std::string_view kind, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  Add(At(member).sent, kind, bytes);
}

void Accounting::Received(int member, std::string_view kind, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  Add(At(member).received, kind, bytes);
}

void Accounting::Matched(int member, std::size_t particles, double busy_seconds) {
  std::lock_guard lock(mutex_);
  Member& m = At(member);
  m.particles += particles;
  m.busy_seconds += busy_seconds;
}

void Accounting::Load(int member, const wire::WorkerLoad& load) {
  std::lock_guard lock(mutex_);
  Member& m = At(member);
  const double elapsed = load.wall_seconds() - m.last_wall;
  if (!m.has_clock || elapsed < 0) {  // first sample, or the worker restarted
    m.has_clock = true;
  } else if (elapsed < 0.25) {
    return;
  } else {
    m.load_samples.push_back(100.0 * (load.cpu_seconds() - m.last_cpu) / elapsed);
  }
  m.last_cpu = load.cpu_seconds();
  m.last_wall = load.wall_seconds();
}

void Accounting::Count(Counter counter, double amount) {
  std::lock_guard lock(mutex_);
  counters_[static_cast<std::size_t>(counter)] += amount;
}

double Accounting::Get(Counter counter) const {
  std::lock_guard lock(mutex_);
  return counters_[static_cast<std::size_t>(counter)];
}

nlohmann::json Accounting::ToJson() const {
  std::lock_guard lock(mutex_);
  nlohmann::json json;
  json["architecture"] = architecture_;
  Bytes sent_by_kind, received_by_kind;
  nlohmann::json workers = nlohmann::json::array();
  for (std::size_t i = 0; i < members_.size(); ++i) {
    const Member& m = members_[i];
    for (const auto& [kind, n] : m.sent) Add(sent_by_kind, kind, n);
    for (const auto& [kind, n] : m.received) Add(received_by_kind, kind, n);
    workers.push_back({{"endpoint", names_[i]},
                       {"particles_matched", m.particles},
                       {"busy_seconds", m.busy_seconds},
                       {"bytes_sent", m.sent},
                       {"bytes_received", m.received},
                       {"bytes_sent_total", Sum(m.sent)},
                       {"bytes_received_total", Sum(m.received)},
                       {"cpu_load", LoadJson(m.load_samples)}});
  }
  json["workers"] = workers;
  json["local"] = {{"particles_matched", local_.particles}, {"busy_seconds", local_.busy_seconds}};
  json["bytes_sent"] = sent_by_kind;
  json["bytes_received"] = received_by_kind;
  json["bytes_sent_total"] = Sum(sent_by_kind);
  json["bytes_received_total"] = Sum(received_by_kind);
  for (std::size_t c = 0; c < counters_.size(); ++c) json[kCounterNames[c]] = counters_[c];
  return json;
}

}  // namespace dgmap::transport
