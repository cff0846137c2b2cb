#include "transport/accounting.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace dgmap::transport {

Accounting::Accounting(std::string architecture, std::vector<std::string> member_names)
    : architecture_(std::move(architecture)),
      names_(std::move(member_names)),
      members_(names_.size()) {}

Accounting::Member& Accounting::At(int member) {
  if (member < 0 || member >= static_cast<int>(members_.size())) return local_;
  return members_[static_cast<std::size_t>(member)];
}

void Accounting::Sent(int member, std::string_view type, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  auto& sent = At(member).sent;
  auto it = sent.find(type);
  if (it == sent.end()) it = sent.emplace(std::string(type), 0).first;
  it->second += bytes;
}

void Accounting::Received(int member, std::string_view type, std::size_t bytes) {
  std::lock_guard lock(mutex_);
  auto& received = At(member).received;
  auto it = received.find(type);
  if (it == received.end()) it = received.emplace(std::string(type), 0).first;
  it->second += bytes;
}

void Accounting::Matched(int member, std::size_t particles, double busy_seconds) {
  std::lock_guard lock(mutex_);
  Member& m = At(member);
  m.particles += particles;
  m.busy_seconds += busy_seconds;
}

void Accounting::Load(int member, const WorkerLoad& load) {
  std::lock_guard lock(mutex_);
  Member& m = At(member);
  if (!m.has_clock || load.wall_seconds < m.last_wall) {  // first sample, or the worker restarted
    m.has_clock = true;
    m.last_cpu = load.cpu_seconds;
    m.last_wall = load.wall_seconds;
    return;
  }
  const double elapsed = load.wall_seconds - m.last_wall;
  if (elapsed < 0.25) return;
  m.load_samples.push_back(100.0 * (load.cpu_seconds - m.last_cpu) / elapsed);
  m.last_cpu = load.cpu_seconds;
  m.last_wall = load.wall_seconds;
}

void Accounting::Count(std::string_view counter, double amount) {
  std::lock_guard lock(mutex_);
  auto it = counters_.find(counter);
  if (it == counters_.end()) it = counters_.emplace(std::string(counter), 0.0).first;
  it->second += amount;
}

namespace {

std::uint64_t Sum(const std::map<std::string, std::uint64_t, std::less<>>& bytes) {
  std::uint64_t total = 0;
  for (const auto& [type, n] : bytes) total += n;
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

}  // namespace

std::uint64_t Accounting::bytes_sent() const {
  std::lock_guard lock(mutex_);
  std::uint64_t total = Sum(local_.sent);
  for (const Member& m : members_) total += Sum(m.sent);
  return total;
}

std::uint64_t Accounting::bytes_received() const {
  std::lock_guard lock(mutex_);
  std::uint64_t total = Sum(local_.received);
  for (const Member& m : members_) total += Sum(m.received);
  return total;
}

nlohmann::json Accounting::ToJson() const {
  std::lock_guard lock(mutex_);
  nlohmann::json json;
  json["architecture"] = architecture_;
  std::map<std::string, std::uint64_t> sent_by_type, received_by_type;
  nlohmann::json workers = nlohmann::json::array();
  for (std::size_t i = 0; i < members_.size(); ++i) {
    const Member& m = members_[i];
    for (const auto& [type, n] : m.sent) sent_by_type[type] += n;
    for (const auto& [type, n] : m.received) received_by_type[type] += n;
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
  json["bytes_sent"] = sent_by_type;
  json["bytes_received"] = received_by_type;
  std::uint64_t sent = 0, received = 0;
  for (const auto& [type, n] : sent_by_type) sent += n;
  for (const auto& [type, n] : received_by_type) received += n;
  json["bytes_sent_total"] = sent;
  json["bytes_received_total"] = received;
  for (const auto& [name, value] : counters_) json[name] = value;
  return json;
}

}  // namespace dgmap::transport
