#include "transport/accounting.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace dgmap::transport {
namespace {

constexpr const char* kCounterNames[] = {"worker_joins",
                                         "worker_failures",
                                         "worker_deaths",
                                         "worker_busy",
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

void Add(nlohmann::json& bytes, std::string_view kind, std::uint64_t n) {
  nlohmann::json& entry = bytes[std::string(kind)];
  entry = (entry.is_null() ? 0 : entry.get<std::uint64_t>()) + n;
}

std::uint64_t Sum(const nlohmann::json& bytes) {
  std::uint64_t total = 0;
  for (const auto& n : bytes) total += n.get<std::uint64_t>();
  return total;
}

nlohmann::json LoadJson(const std::vector<double>& samples) {
  if (samples.empty()) return {{"samples", 0}};
  const double mean =
      std::accumulate(samples.begin(), samples.end(), 0.0) / static_cast<double>(samples.size());
  double variance = 0.0;
  for (double s : samples) variance += (s - mean) * (s - mean);
  return {{"samples", samples.size()},
          {"mean_percent", mean},
          {"std_percent", std::sqrt(variance / static_cast<double>(samples.size()))},
          {"max_percent", *std::max_element(samples.begin(), samples.end())}};
}

}  // namespace

Accounting::Accounting(std::string architecture, const std::vector<std::string>& member_names)
    : clocks_(member_names.size()) {
  json_["architecture"] = std::move(architecture);
  json_["local"] = {{"particles_matched", 0}, {"busy_seconds", 0.0}};
  json_["workers"] = nlohmann::json::array();
  for (const std::string& name : member_names)
    json_["workers"].push_back({{"endpoint", name},
                                {"particles_matched", 0},
                                {"busy_seconds", 0.0},
                                {"bytes_sent", nlohmann::json::object()},
                                {"bytes_received", nlohmann::json::object()}});
}

nlohmann::json& Accounting::At(int member) {
  if (member < 0 || member >= static_cast<int>(clocks_.size())) return json_["local"];
  return json_["workers"][static_cast<std::size_t>(member)];
}

void Accounting::Sent(int member, std::string_view kind, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  Add(At(member)["bytes_sent"], kind, bytes);
}

void Accounting::Received(int member, std::string_view kind, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  Add(At(member)["bytes_received"], kind, bytes);
}

void Accounting::Matched(int member, std::size_t particles, double busy_seconds) {
  std::lock_guard lock(mutex_);
  nlohmann::json& m = At(member);
  m["particles_matched"] = m["particles_matched"].get<std::uint64_t>() + particles;
  m["busy_seconds"] = m["busy_seconds"].get<double>() + busy_seconds;
}

void Accounting::Load(int member, const wire::WorkerLoad& load) {
  std::lock_guard lock(mutex_);
  if (member < 0 || member >= static_cast<int>(clocks_.size())) return;
  Clock& clock = clocks_[static_cast<std::size_t>(member)];
  const double elapsed = load.wall_seconds() - clock.wall;
  if (clock.known && elapsed < 0.25 && elapsed >= 0) return;
  // (The first sample, or a worker that restarted, only sets the clocks.)
  if (clock.known && elapsed >= 0)
    clock.samples.push_back(100.0 * (load.cpu_seconds() - clock.cpu) / elapsed);
  clock = {true, load.cpu_seconds(), load.wall_seconds(), std::move(clock.samples)};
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
  nlohmann::json json = json_;
  nlohmann::json sent = nlohmann::json::object(), received = nlohmann::json::object();
  for (std::size_t i = 0; i < clocks_.size(); ++i) {
    nlohmann::json& worker = json["workers"][i];
    for (const auto& [kind, n] : worker["bytes_sent"].items()) Add(sent, kind, n);
    for (const auto& [kind, n] : worker["bytes_received"].items()) Add(received, kind, n);
    worker["bytes_sent_total"] = Sum(worker["bytes_sent"]);
    worker["bytes_received_total"] = Sum(worker["bytes_received"]);
    worker["cpu_load"] = LoadJson(clocks_[i].samples);
  }
  json["local"].erase("bytes_sent");
  json["local"].erase("bytes_received");
  json["bytes_sent"] = sent;
  json["bytes_received"] = received;
  json["bytes_sent_total"] = Sum(sent);
  json["bytes_received_total"] = Sum(received);
  for (std::size_t c = 0; c < counters_.size(); ++c) json[kCounterNames[c]] = counters_[c];
  return json;
}

}  // namespace dgmap::transport
