#include "transport/stateful_backend.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <numeric>
#include <sstream>
#include <thread>
#include <unordered_set>

#include "transport/accounting.h"
#include "transport/keyed_map.h"
#include "transport/sockets.h"
#include "transport/thread_team.h"

namespace dgmap::transport {

std::vector<int> ParseSplit(const std::string& split) {
  if (split.empty() || split == "auto") return {};
  std::vector<int> counts;
  std::stringstream stream(split);
  std::string item;
  while (std::getline(stream, item, ',')) {
    std::size_t used = 0;
    int count = -1;
    try {
      count = std::stoi(item, &used);
    } catch (const std::exception&) {
    }
    if (count < 0 || used != item.size())
      throw std::invalid_argument("split '" + split + "': '" + item + "' is not a count");
    counts.push_back(count);
  }
  return counts;
}

namespace {

using Clock = std::chrono::steady_clock;
using KeySet = std::unordered_set<PatchKey, PatchKeyHash>;

constexpr int kLocalOwner = -1;
constexpr int kNobody = -2;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

std::string Topic(int member) { return "m" + std::to_string(member) + "."; }

// What one processed scan leaves for the lazy registrations: the scan, prepared once.
struct StepScan {
  std::uint64_t step = 0;
  geometry::LaserScan scan;
  matching::PreparedScan prepared;
};

// A scan that a worker registered into its copy of a particle's map and the container has not.
struct Registration {
  std::uint64_t step = 0;
  std::uint32_t slot = 0;  // the slot that processed it (it names the patches)
  geometry::Pose2 pose;
  std::shared_ptr<const StepScan> scan;
};

struct ContainerSlot {
  KeyedMap map;
  std::vector<Registration> pending;
};

}  // namespace

struct StatefulBackend::Impl {
  struct Member {
    enum class State { kAbsent, kLive, kDead };
    int index = 0;
    std::string endpoint;
    zmq::socket_t control;
    State state = State::kAbsent;
    std::uint32_t epoch = 0;
    int incarnation = kNobody;  // names (member, epoch) in created_by
    std::uint64_t instance = 0;
    Clock::time_point last_heard;
    Clock::time_point last_ping;
    Clock::time_point opened;  // of the control socket
    KeySet sent;               // patches sent to this incarnation
    double rate = 0.0;         // particles per second, 0: not measured yet
    // The current step.
    std::vector<std::uint32_t> step_slots;
    std::size_t step_received = 0;
    double step_busy = 0.0;  // matching time its replies report
    bool resent = false;
    Clock::time_point published, completed;
    std::string sensor_bytes;
  };

  explicit Impl(StatefulOptions stateful_options)
      : options(std::move(stateful_options)),
        fixed_split(ParseSplit(options.split)),
        run_id(FreshIdentifier()),
        accounting("stateful", options.endpoints),
        local_pool(std::max(1, options.local_threads)) {
    if (!fixed_split.empty() && fixed_split.size() != options.endpoints.size())
      throw std::invalid_argument("split '" + options.split + "' has " +
                                  std::to_string(fixed_split.size()) + " counts for " +
                                  std::to_string(options.endpoints.size()) + " workers");
    for (std::size_t i = 0; i < options.endpoints.size(); ++i) {
      auto member = std::make_unique<Member>();
      member->index = static_cast<int>(i);
      member->endpoint = options.endpoints[i];
      members.push_back(std::move(member));
    }
  }

  ~Impl() {
    stopping = true;
    if (recipient.joinable()) recipient.join();
    for (auto& member : members)
      if (member->state == Member::State::kLive) SendControl(*member, EndSession{});
  }

  // --- start -------------------------------------------------------------------------------------

  void Start(int count, const matching::MatcherOptions& matcher_options,
             const grid::GridOptions& grid_options) {
    particle_count = count;
    matcher = matcher_options;
    grid = grid_options;
    if (!fixed_split.empty() &&
        std::accumulate(fixed_split.begin(), fixed_split.end(), 0) > particle_count)
      throw std::invalid_argument("split '" + options.split + "' hands out more than " +
                                  std::to_string(count) + " particles");
    container.assign(static_cast<std::size_t>(count), ContainerSlot{KeyedMap(grid), {}});
    owners.assign(static_cast<std::size_t>(count), kLocalOwner);
    announced.clear();
    pub = OpenSocket(context, zmq::socket_type::pub, options.limits);
    pub.bind("tcp://*:*");
    pull = OpenSocket(context, zmq::socket_type::pull, options.limits);
    pull.bind("tcp://*:*");
    broadcast_port = PortOf(pub.get(zmq::sockopt::last_endpoint));
    reply_port = PortOf(pull.get(zmq::sockopt::last_endpoint));
    recipient = std::thread([this] { RecipientLoop(); });
    for (auto& member : members) OpenControl(*member);
    // Workers that are up now take part from the first scan; the others join when they answer.
    const auto deadline = Clock::now() + options.join_wait;
    while (Clock::now() < deadline) {
      PollControl(/*join=*/true);
      bool all = true;
      for (auto& member : members) all = all && member->state == Member::State::kLive;
      if (all) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    next_step = 0;
    std::vector<int> identity(static_cast<std::size_t>(count));
    std::iota(identity.begin(), identity.end(), 0);
    Synchronize(identity, /*force_index=*/true);
  }

  void OpenControl(Member& member) {
    member.opened = Clock::now();
    member.control = OpenSocket(context, zmq::socket_type::dealer, options.limits);
    member.control.set(zmq::sockopt::immediate, 1);
    member.control.connect(member.endpoint);
  }

  static std::uint32_t PortOf(const std::string& endpoint) {
    return static_cast<std::uint32_t>(std::stoul(endpoint.substr(endpoint.rfind(':') + 1)));
  }

  // --- sending (main thread only) --------------------------------------------------------------

  Envelope MakeEnvelope(Body body) {
    return {kProtocolVersion, run_id, ++sequence, std::move(body)};
  }

  bool SendControl(Member& member, Body body) {
    const Envelope envelope = MakeEnvelope(std::move(body));
    const std::string bytes = Encode(envelope);
    return SendControlBytes(member, BodyName(envelope.body), bytes);
  }

  bool SendControlBytes(Member& member, std::string_view type, const std::string& bytes) {
    if (!SendFrame(member.control, bytes)) return false;
    accounting.Sent(member.index, type, bytes.size());
    return true;
  }

  // To every live subscriber (over TCP each one gets its own copy, so each is counted).
  void PublishAll(std::string_view type, const std::string& bytes) {
    SendFrame(pub, "all", true);
    SendFrame(pub, bytes);
    for (auto& member : members)
      if (member->state == Member::State::kLive) accounting.Sent(member->index, type, bytes.size());
  }

  // --- the recipient thread --------------------------------------------------------------------

  void RecipientLoop() {
    while (!stopping) {
      std::optional<std::vector<zmq::message_t>> parts;
      try {
        parts = ReceiveParts(pull, std::chrono::milliseconds(20));
      } catch (const zmq::error_t& error) {
        spdlog::error("stateful recipient: {}", error.what());
        continue;
      }
      if (!parts) continue;
      if (parts->size() != 1) {
        LogRejected("stateful recipient",
                    "a message of " + std::to_string(parts->size()) + " parts (expected 1)");
        continue;
      }
      std::optional<Envelope> envelope = Decode(parts->front().data(), parts->front().size(),
                                                options.limits, run_id, "stateful recipient");
      if (!envelope) continue;
      std::lock_guard lock(mutex);
      OnPushed(std::move(*envelope), parts->front().size());
    }
  }

  static std::pair<std::uint32_t, std::uint32_t> SenderOf(const Body& body) {
    if (auto* m = std::get_if<WorkReply>(&body)) return {m->member, m->epoch};
    if (auto* m = std::get_if<ResampleMessage>(&body)) return {m->member, m->epoch};
    if (auto* m = std::get_if<ParticlesAck>(&body)) return {m->member, m->epoch};
    if (auto* m = std::get_if<MissingPatches>(&body)) return {m->member, m->epoch};
    if (auto* m = std::get_if<Recover>(&body)) return {m->member, m->epoch};
    return {UINT32_MAX, 0};
  }

  // Called with the mutex held.
  void OnPushed(Envelope envelope, std::size_t bytes) {
    const auto [index, epoch] = SenderOf(envelope.body);
    if (index >= members.size()) {
      LogRejected("stateful recipient",
                  std::string("a ") + BodyName(envelope.body) + " from no member");
      return;
    }
    Member& member = *members[index];
    accounting.Received(member.index, BodyName(envelope.body), bytes);
    // A worker we declared dead (or an older session of it) may still talk: not to us any more.
    if (member.state != Member::State::kLive || epoch != member.epoch) {
      accounting.Count(Counter::kStaleMessages);
      return;
    }
    member.last_heard = Clock::now();
    auto* reply = std::get_if<WorkReply>(&envelope.body);
    if (reply == nullptr) {
      inbox.emplace_back(member.index, std::move(envelope.body));
      changed.notify_all();
      return;
    }
    if (!in_step || reply->step != current_step) return;  // a resend of an earlier step
    std::size_t taken = 0;
    if (!reply->pose_steps.empty() && reply->pose_steps.size() != reply->results.size()) return;
    for (std::size_t i = 0; i < reply->results.size(); ++i) {
      ParticleResult particle = reply->results[i];
      const std::uint32_t slot = particle.slot;
      if (slot >= received.size() || step_owners[slot] != member.index || received[slot]) continue;
      if (!reply->pose_steps.empty()) {
        particle.result.pose = ApplyStep(step_work[slot].predicted, reply->pose_steps[i]);
        const geometry::Pose2& p = particle.result.pose;
        if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.theta)) {
          LogRejected("stateful recipient", "a WorkReply pose step that gives no finite pose");
          continue;
        }
      }
      results[slot] = particle.result;
      received[slot] = 1;
      --outstanding;
      ++member.step_received;
      ++taken;
      container[slot].pending.push_back({current_step, slot, particle.result.pose, step_scan});
      created_by[current_step][slot] = member.incarnation;
    }
    if (member.step_received == member.step_slots.size()) member.completed = Clock::now();
    accounting.Matched(member.index, taken, reply->load.busy_seconds);
    member.step_busy += reply->load.busy_seconds;
    if (reply->load.wall_seconds > 0) accounting.Load(member.index, ToProto(reply->load));
    changed.notify_all();
  }

  // --- the container ---------------------------------------------------------------------------

  // Registers the scans a worker registered and the container has not, through the same pure
  // function, so the container's map is bit for bit the worker's. Patches are named as a worker
  // names them: after the last step before each IndexMessage (and after the last registration),
  // so that the names in a Particles message are the ones the worker holds.
  void Flush(std::size_t slot) {
    ContainerSlot& entry = container[slot];
    for (std::size_t i = 0; i < entry.pending.size(); ++i) {
      const Registration& registration = entry.pending[i];
      const filter::ScanStep step{registration.step, &registration.scan->scan,
                                  &registration.scan->prepared,
                                  /*match=*/false};
      filter::ParticleWork at;
      at.predicted = registration.pose;
      filter::ProcessParticle(entry.map.grid(), step, at, matcher);
      const bool synced =
          registration.step < indexed_after.size() && indexed_after[registration.step];
      if (synced || i + 1 == entry.pending.size())
        entry.map.NameChanges(registration.step, registration.slot);
    }
    if (!entry.pending.empty())
      accounting.Count(Counter::kLazyRegistrations, static_cast<double>(entry.pending.size()));
    entry.pending.clear();
  }

  void RunLocal(std::uint32_t slot, const filter::ParticleWork work,
                std::shared_ptr<const StepScan> scan, bool match, bool rescue) {
    const auto start = Clock::now();
    Flush(slot);
    ContainerSlot& entry = container[slot];
    const filter::ScanStep step{scan->step, &scan->scan, &scan->prepared, match};
    const matching::MatchResult result =
        filter::ProcessParticle(entry.map.grid(), step, work, matcher);
    entry.map.NameChanges(scan->step, slot);
    std::lock_guard lock(mutex);
    results[slot] = result;
    received[slot] = 1;
    --outstanding;
    created_by[scan->step][slot] = kLocalOwner;
    accounting.Matched(Accounting::kLocal, 1, SecondsSince(start));
    if (rescue) accounting.Count(Counter::kRescuedParticles);
    ++local_done;
    if (local_done == local_count) local_completed = Clock::now();
    changed.notify_all();
  }

  // --- one processed scan ----------------------------------------------------------------------

  std::vector<matching::MatchResult> ProcessParticles(const filter::ScanStep& scan_step,
                                                      std::span<const filter::ParticleWork> work) {
    auto scan = std::make_shared<StepScan>(
        StepScan{scan_step.sequence, *scan_step.scan, *scan_step.prepared});
    const std::size_t n = work.size();
    if (created_by.size() <= scan_step.sequence) created_by.resize(scan_step.sequence + 1);
    created_by[scan_step.sequence].assign(n, kNobody);
    std::unique_lock lock(mutex);
    in_step = true;
    current_step = scan_step.sequence;
    step_match = scan_step.match;
    step_scan = scan;
    results.assign(n, {});
    received.assign(n, 0);
    outstanding = n;
    step_owners = owners;
    step_work.assign(work.begin(), work.end());
    local_count = 0;
    local_done = 0;
    const auto start = Clock::now();
    for (auto& member : members) {
      member->step_slots.clear();
      member->step_received = 0;
      member->step_busy = 0.0;
      member->resent = false;
    }
    for (std::size_t slot = 0; slot < n; ++slot)
      if (owners[slot] >= 0)
        members[static_cast<std::size_t>(owners[slot])]->step_slots.push_back(
            static_cast<std::uint32_t>(slot));
    for (auto& pointer : members) {
      Member& member = *pointer;
      if (member.state != Member::State::kLive) continue;
      // A member without particles this step still gets a (scan-less) SensorData: the protocol
      // moves in lock step, sync(s) → SensorData(s) → sync(s + 1).
      SensorData sensor;
      sensor.step = scan_step.sequence;
      sensor.match = scan_step.match;
      if (!member.step_slots.empty()) sensor.scan = *scan_step.scan;
      sensor.slots = member.step_slots;
      for (std::uint32_t slot : member.step_slots) sensor.work.push_back(work[slot]);
      member.sensor_bytes = Encode(MakeEnvelope(std::move(sensor)));
      SendFrame(pub, Topic(member.index), true);
      SendFrame(pub, member.sensor_bytes);
      accounting.Sent(member.index, "SensorData", member.sensor_bytes.size());
      member.published = member.last_heard = Clock::now();
    }
    for (std::size_t slot = 0; slot < n; ++slot) {
      if (owners[slot] != kLocalOwner) continue;
      ++local_count;
      local_pool.Post([this, slot, w = work[slot], scan, match = scan_step.match] {
        RunLocal(static_cast<std::uint32_t>(slot), w, scan, match, false);
      });
    }
    accounting.Count(
        Counter::kRawScanAndParticleBytes,
        static_cast<double>(4 * scan_step.scan->ranges.size() + 32 * n));  // floats; x, y, θ, w
    while (outstanding > 0) {
      changed.wait_for(lock, std::chrono::milliseconds(10));
      HandleInboxDuringStep();
      WatchMembers(work);
    }
    in_step = false;
    const double wait = SecondsSince(start);
    accounting.Count(Counter::kStepWaitSeconds, wait);
    // What the slowest member's matching does not explain: messages on their way, queues,
    // and the main robot's own hand-offs.
    double busiest = 0.0;
    for (const auto& member : members) busiest = std::max(busiest, member->step_busy);
    if (local_count > 0)
      busiest = std::max(busiest, std::chrono::duration<double>(local_completed - start).count());
    accounting.Count(Counter::kNetworkWaitSeconds, std::max(0.0, wait - busiest));
    MeasureRates(start);
    ++steps;
    return std::move(results);
  }

  // Called with the mutex held.
  void HandleInboxDuringStep() {
    while (!inbox.empty()) {
      auto [index, body] = std::move(inbox.front());
      inbox.pop_front();
      Member& member = *members[static_cast<std::size_t>(index)];
      if (auto* recover = std::get_if<Recover>(&body); recover && recover->step == current_step) {
        accounting.Count(Counter::kRecoveries);
        ResendStep(member);
      }
      // Anything else is a late answer of an earlier handshake: nothing to do now.
    }
  }

  void ResendStep(Member& member) {
    if (!sync_bytes.empty()) SendControlBytes(member, sync_type, sync_bytes);
    if (!member.sensor_bytes.empty()) SendControlBytes(member, "SensorData", member.sensor_bytes);
  }

  // Called with the mutex held: resend to a silent worker, and give up on a dead one.
  void WatchMembers(std::span<const filter::ParticleWork> work) {
    const auto now = Clock::now();
    for (auto& pointer : members) {
      Member& member = *pointer;
      if (member.state != Member::State::kLive || member.step_received == member.step_slots.size())
        continue;
      const auto silent = now - member.last_heard;
      if (silent > options.resend_after && !member.resent) {
        // A SUB that joined late or a dropped broadcast: the same again, over the control socket.
        member.resent = true;
        accounting.Count(Counter::kSensorResends);
        ResendStep(member);
      }
      if (silent > options.timeout) {
        const std::vector<std::uint32_t> slots = member.step_slots;
        DeclareDead(member, "no WorkReply");
        for (std::uint32_t slot : slots) {
          if (received[slot]) continue;
          // The container holds the particle (lazily): match it here.
          step_owners[slot] = kLocalOwner;
          ++local_count;
          local_pool.Post([this, slot, w = work[slot], scan = step_scan, match = step_match] {
            RunLocal(slot, w, scan, match, true);
          });
        }
      }
    }
  }

  void DeclareDead(Member& member, const char* why) {
    spdlog::warn(
        "stateful: worker {} silent for {} ms ({}): its particles are processed here until it "
        "answers again",
        member.endpoint,
        std::chrono::duration_cast<std::chrono::milliseconds>(options.timeout).count(), why);
    member.state = Member::State::kDead;
    ++member.epoch;  // whatever it still sends is stale
    for (std::size_t slot = 0; slot < owners.size(); ++slot)
      if (owners[slot] == member.index) owners[slot] = kLocalOwner;
    membership_changed = true;
    accounting.Count(Counter::kWorkerDeaths);
  }

  void MeasureRates(Clock::time_point start) {
    // Particles per second of wall time from SensorData to the last reply: what the split must
    // balance (it includes the network and whatever else runs on that computer).
    for (auto& pointer : members) {
      Member& member = *pointer;
      if (member.state != Member::State::kLive || member.step_slots.size() < 2) continue;
      const double seconds =
          std::chrono::duration<double>(member.completed - member.published).count();
      if (seconds <= 0) continue;
      const double rate = static_cast<double>(member.step_slots.size()) / seconds;
      member.rate = member.rate == 0.0 ? rate : 0.7 * member.rate + 0.3 * rate;
    }
    if (local_count >= 2) {
      const double seconds = std::chrono::duration<double>(local_completed - start).count();
      if (seconds > 0) {
        const double rate = static_cast<double>(local_count) / seconds;
        local_rate = local_rate == 0.0 ? rate : 0.7 * local_rate + 0.3 * rate;
      }
    }
  }

  // --- between scans -----------------------------------------------------------------------------

  void Resample(std::span<const int> parents) {
    next_step = current_step + 1;
    PollControl(/*join=*/true);
    Synchronize(std::vector<int>(parents.begin(), parents.end()), false);
  }

  // Reads pongs; pings absent and dead workers; (re)starts the ones that answer.
  void PollControl(bool join) {
    std::vector<Member*> answering;
    for (auto& pointer : members) {
      Member& member = *pointer;
      if (!member.control) continue;
      for (int i = 0; i < 64; ++i) {
        auto parts = ReceiveParts(member.control, std::chrono::milliseconds(0));
        if (!parts) break;
        if (parts->size() != 1) continue;
        std::optional<Envelope> envelope =
            Decode(parts->front().data(), parts->front().size(), options.limits, run_id,
                   "stateful control " + member.endpoint);
        if (!envelope) continue;
        accounting.Received(member.index, BodyName(envelope->body), parts->front().size());
        if (auto* pong = std::get_if<Pong>(&envelope->body)) {
          if (member.state == Member::State::kLive && pong->instance != member.instance) {
            std::lock_guard lock(mutex);
            DeclareDead(member, "restarted");
          }
          member.instance = pong->instance;
          if (member.state != Member::State::kLive &&
              std::find(answering.begin(), answering.end(), &member) == answering.end())
            answering.push_back(&member);
        }
      }
      if (member.state != Member::State::kLive &&
          Clock::now() - member.last_ping > options.ping_interval) {
        // Lazy Pirate: now and then a fresh socket, which connects at once (one that has been
        // failing for a while only retries after its back-off) and drops stale messages; not
        // on every ping, so that a slow answer is not thrown away with its socket.
        if (Clock::now() - member.opened >
            std::max<Clock::duration>(std::chrono::seconds(1), 4 * options.ping_interval))
          OpenControl(member);
        member.last_ping = Clock::now();
        SendControl(member, Ping{sequence});
      }
    }
    if (join)
      for (Member* member : answering) Join(*member);
  }

  void Join(Member& member) {
    {
      std::lock_guard lock(mutex);
      ++member.epoch;
      member.incarnation = next_incarnation++;
      member.sent.clear();
    }
    StartPackage start;
    start.member = static_cast<std::uint32_t>(member.index);
    start.epoch = member.epoch;
    start.particle_count = static_cast<std::uint32_t>(particle_count);
    start.matcher = matcher;
    start.grid = grid;
    start.main_host = options.advertised_host;
    start.broadcast_port = broadcast_port;
    start.reply_port = reply_port;
    start.next_step = next_step;
    if (!SendControl(member, start)) return;
    const auto deadline = Clock::now() + options.timeout;
    while (Clock::now() < deadline) {
      auto parts = ReceiveParts(member.control, std::chrono::milliseconds(20));
      if (!parts || parts->size() != 1) continue;
      std::optional<Envelope> envelope =
          Decode(parts->front().data(), parts->front().size(), options.limits, run_id,
                 "stateful control " + member.endpoint);
      if (!envelope) continue;
      accounting.Received(member.index, BodyName(envelope->body), parts->front().size());
      auto* pong = std::get_if<Pong>(&envelope->body);
      if (pong && pong->in_session && pong->epoch == member.epoch) {
        std::lock_guard lock(mutex);
        member.state = Member::State::kLive;
        member.instance = pong->instance;
        member.last_heard = Clock::now();
        member.rate = 0.0;
        joined_now.push_back(member.index);
        membership_changed = true;
        accounting.Count(Counter::kWorkerJoins);
        spdlog::info("stateful: worker {} joined at step {} (epoch {})", member.endpoint, next_step,
                     member.epoch);
        return;
      }
    }
    spdlog::warn("stateful: worker {} answered a ping but not the StartPackage", member.endpoint);
  }

  // How many particles each member should hold (members, then the main robot last).
  std::vector<int> Quotas() {
    const std::size_t k = members.size();
    std::vector<int> quota(k + 1, 0);
    int handed_out = 0;
    if (!fixed_split.empty()) {
      for (std::size_t m = 0; m < k; ++m)
        if (members[m]->state == Member::State::kLive) handed_out += quota[m] = fixed_split[m];
      quota[k] = particle_count - handed_out;
      return quota;
    }
    // "auto": in proportion to the measured rates (unmeasured members count as the mean).
    std::vector<double> weight(k + 1, 0.0);
    double known = 0.0;
    int known_count = 0;
    for (std::size_t m = 0; m < k; ++m)
      if (members[m]->state == Member::State::kLive && members[m]->rate > 0) {
        known += members[m]->rate;
        ++known_count;
      }
    if (options.local_threads > 0 && local_rate > 0) {
      known += local_rate;
      ++known_count;
    }
    const double mean = known_count > 0 ? known / known_count : 1.0;
    bool any_remote = false;
    for (std::size_t m = 0; m < k; ++m)
      if (members[m]->state == Member::State::kLive) {
        weight[m] = members[m]->rate > 0 ? members[m]->rate : mean;
        any_remote = true;
      }
    if (options.local_threads > 0 || !any_remote) weight[k] = local_rate > 0 ? local_rate : mean;
    const double total = std::accumulate(weight.begin(), weight.end(), 0.0);
    // Largest remainders, so that the counts add up to N exactly.
    std::vector<std::pair<double, std::size_t>> remainders;
    for (std::size_t m = 0; m <= k; ++m) {
      const double exact = particle_count * weight[m] / total;
      quota[m] = static_cast<int>(std::floor(exact));
      handed_out += quota[m];
      remainders.emplace_back(exact - quota[m], m);
    }
    std::sort(remainders.begin(), remainders.end(),
              [](const auto& a, const auto& b) { return a.first > b.first; });
    for (std::size_t i = 0; handed_out < particle_count; ++i, ++handed_out)
      ++quota[remainders[i % remainders.size()].second];
    return quota;
  }

  // The owners after resampling: a child stays with whoever holds its parent while that member's
  // quota allows (no transfer), the rest fill the remaining quotas.
  std::vector<int> Assign(const std::vector<int>& parents, const std::vector<int>& quota) {
    const std::size_t k = members.size();
    auto column = [k](int owner) {
      return owner == kLocalOwner ? k : static_cast<std::size_t>(owner);
    };
    std::vector<int> count(k + 1, 0);
    std::vector<int> assigned(parents.size(), kNobody);
    for (std::size_t i = 0; i < parents.size(); ++i) {
      const int holder = owners[static_cast<std::size_t>(parents[i])];
      if (count[column(holder)] < quota[column(holder)]) {
        assigned[i] = holder;
        ++count[column(holder)];
      }
    }
    std::size_t next = 0;
    for (std::size_t i = 0; i < parents.size(); ++i) {
      if (assigned[i] != kNobody) continue;
      while (count[next] >= quota[next]) ++next;
      assigned[i] = next == k ? kLocalOwner : static_cast<int>(next);
      ++count[next];
    }
    return assigned;
  }

  std::vector<int> CurrentCounts() const {
    std::vector<int> count(members.size() + 1, 0);
    for (int owner : owners)
      ++count[owner == kLocalOwner ? members.size() : static_cast<std::size_t>(owner)];
    return count;
  }

  // Worth moving particles? Only if the slowest member would finish at least 10% sooner.
  bool BetterSplit(const std::vector<int>& proposed) const {
    const std::vector<int> current = CurrentCounts();
    auto makespan = [&](const std::vector<int>& counts) {
      double worst = 0.0;
      for (std::size_t m = 0; m < counts.size(); ++m) {
        if (counts[m] == 0) continue;
        const double rate = m < members.size() ? members[m]->rate : local_rate;
        if (rate <= 0) return std::numeric_limits<double>::infinity();
        worst = std::max(worst, counts[m] / rate);
      }
      return worst;
    };
    return makespan(proposed) < 0.9 * makespan(current);
  }

  void Synchronize(const std::vector<int>& parents, bool force_index) {
    const std::size_t n = parents.size();
    bool identity = true;
    for (std::size_t i = 0; i < n; ++i) identity = identity && parents[i] == static_cast<int>(i);

    // 1. Who holds what next.
    std::vector<int> quota = Quotas();
    const bool rebalance_due =
        fixed_split.empty() && ++steps_since_rebalance >= options.rebalance_interval;
    if (!membership_changed && !force_index && fixed_split.empty()) {
      std::vector<int> current = CurrentCounts();
      if (!(rebalance_due && BetterSplit(quota)))
        quota = current;  // keep the split as it is
      else {
        accounting.Count(Counter::kRebalances);
        steps_since_rebalance = 0;
      }
    }
    const std::vector<int> assigned = Assign(parents, quota);

    // 2. Bring the container up to date where a particle moves to another member, before the
    //    parent's map is copied to its children.
    std::vector<char> flushed(n, 0);
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t parent = static_cast<std::size_t>(parents[i]);
      if (assigned[i] != owners[parent] && !flushed[parent]) {
        Flush(parent);
        flushed[parent] = 1;
      }
    }
    // 3. Resample the container (and keep the lazy registrations with each copy).
    {
      std::lock_guard lock(mutex);
      filter::ApplyParents(container, parents);
      owners = assigned;
    }

    // 4. GoOn, or the IndexMessage handshake.
    if (!force_index && identity && owners == announced) {
      sync_type = "GoOn";
      sync_bytes = Encode(MakeEnvelope(GoOn{next_step}));
      PublishAll(sync_type, sync_bytes);
      membership_changed = false;
      return;
    }
    IndexMessage index;
    index.next_step = next_step;
    if (next_step > 0) {
      if (indexed_after.size() < next_step) indexed_after.resize(next_step, 0);
      indexed_after[next_step - 1] = 1;  // workers name their changes now (see Flush)
    }
    if (!identity) index.parents.assign(parents.begin(), parents.end());
    index.owners = owners;
    sync_type = "IndexMessage";
    sync_bytes = Encode(MakeEnvelope(std::move(index)));
    PublishAll(sync_type, sync_bytes);
    // Fresh subscribers may not get the broadcast (slow joiner): send it to them directly too.
    for (int m : joined_now)
      SendControlBytes(*members[static_cast<std::size_t>(m)], sync_type, sync_bytes);
    joined_now.clear();
    membership_changed = false;
    Handshake();
    announced = owners;
    accounting.Count(identity ? Counter::kSplitHandshakes : Counter::kResamplingHandshakes);
  }

  bool Believed(const Member& member, const PatchKey& key) const {
    if (member.sent.contains(key)) return true;
    return key.sequence < created_by.size() && key.slot < created_by[key.sequence].size() &&
           created_by[key.sequence][key.slot] == member.incarnation;
  }

  // Builds the Particles message for `slots` (contents for what the member is believed to lack,
  // and for `force`).
  std::string MakeParticles(Member& member, const std::vector<std::uint32_t>& slots,
                            std::uint64_t transfer, const KeySet& force, std::size_t& patches,
                            bool everything = false) {
    Particles particles;
    particles.next_step = next_step;
    particles.transfer = transfer;
    particles.slots = slots;
    KeySet included;
    for (std::uint32_t slot : slots) {
      Flush(slot);
      const KeyedMap& map = container[slot].map;
      particles.patches.maps.push_back(map.Table());
      map.ForEachPatch([&](const PatchKey& key, const std::shared_ptr<const grid::Patch>& patch) {
        if ((everything || !Believed(member, key) || force.contains(key)) &&
            included.insert(key).second)
          particles.patches.contents.push_back(DiffPatch(nullptr, *patch, key, false));
      });
    }
    patches = particles.patches.contents.size();
    for (const auto& table : particles.patches.maps) member.sent.insert(table.begin(), table.end());
    return Encode(MakeEnvelope(std::move(particles)));
  }

  // IndexMessage → ResampleMessage (missing slots) → Particles → ParticlesAck, with every live
  // member; a member that stays silent is declared dead and its particles stay here.
  void Handshake() {
    struct Progress {
      enum class Stage { kAwaitResample, kAwaitAck, kDone } stage = Stage::kAwaitResample;
      std::vector<std::uint32_t> slots;
      std::uint64_t transfer = 0;
      std::string particles_bytes;
      bool resent = false;
      int missing_rounds = 0;
    };
    std::unique_lock lock(mutex);
    std::vector<Progress> progress(members.size());
    for (auto& pointer : members) {
      if (pointer->state == Member::State::kLive)
        pointer->last_heard = Clock::now();
      else
        progress[static_cast<std::size_t>(pointer->index)].stage = Progress::Stage::kDone;
    }
    auto pending = [&] {
      for (std::size_t m = 0; m < members.size(); ++m)
        if (progress[m].stage != Progress::Stage::kDone) {
          if (members[m]->state != Member::State::kLive)
            progress[m].stage = Progress::Stage::kDone;
          else
            return true;
        }
      return false;
    };
    while (pending()) {
      changed.wait_for(lock, std::chrono::milliseconds(10));
      while (!inbox.empty()) {
        auto [index, body] = std::move(inbox.front());
        inbox.pop_front();
        Member& member = *members[static_cast<std::size_t>(index)];
        Progress& p = progress[static_cast<std::size_t>(index)];
        if (auto* resample = std::get_if<ResampleMessage>(&body)) {
          if (p.stage != Progress::Stage::kAwaitResample || resample->next_step != next_step)
            continue;
          std::vector<std::uint32_t> slots;
          for (std::uint32_t slot : resample->missing)
            if (slot < owners.size() && owners[slot] == member.index) slots.push_back(slot);
          if (slots.size() != resample->missing.size())
            LogRejected("stateful handshake",
                        "a ResampleMessage asking for particles that are not the sender's");
          if (slots.empty()) {
            p.stage = Progress::Stage::kDone;
            continue;
          }
          std::size_t patches = 0;
          p.slots = slots;
          p.transfer = ++transfer_counter;
          p.particles_bytes = MakeParticles(member, slots, p.transfer, {}, patches);
          SendControlBytes(member, "Particles", p.particles_bytes);
          accounting.Count(Counter::kParticlesTransferred, static_cast<double>(slots.size()));
          accounting.Count(Counter::kPatchesTransferred, static_cast<double>(patches));
          p.stage = Progress::Stage::kAwaitAck;
          p.resent = false;
          member.last_heard = Clock::now();
        } else if (auto* recover = std::get_if<Recover>(&body)) {
          if (recover->step == next_step && p.stage == Progress::Stage::kAwaitResample) {
            accounting.Count(Counter::kRecoveries);
            SendControlBytes(member, sync_type, sync_bytes);
          }
        } else if (auto* ack = std::get_if<ParticlesAck>(&body)) {
          if (p.stage == Progress::Stage::kAwaitAck && ack->transfer == p.transfer)
            p.stage = Progress::Stage::kDone;
        } else if (auto* missing = std::get_if<MissingPatches>(&body)) {
          if (p.stage != Progress::Stage::kAwaitAck || missing->request != p.transfer) continue;
          accounting.Count(Counter::kMissingPatchRounds);
          KeySet force(missing->patches.begin(), missing->patches.end());
          for (const PatchKey& key : missing->patches) member.sent.erase(key);
          std::size_t patches = 0;
          p.transfer = ++transfer_counter;
          // A worker whose cache cannot hold what it was believed to hold may keep missing
          // something: after a few rounds every patch goes along.
          const bool everything = ++p.missing_rounds >= 3;
          if (everything) accounting.Count(Counter::kFullParticleTransfers);
          p.particles_bytes =
              MakeParticles(member, p.slots, p.transfer, force, patches, everything);
          SendControlBytes(member, "Particles", p.particles_bytes);
          accounting.Count(Counter::kPatchesTransferred, static_cast<double>(patches));
        }
      }
      const auto now = Clock::now();
      for (auto& pointer : members) {
        Member& member = *pointer;
        Progress& p = progress[static_cast<std::size_t>(member.index)];
        if (p.stage == Progress::Stage::kDone || member.state != Member::State::kLive) continue;
        const auto silent = now - member.last_heard;
        if (silent > options.resend_after && !p.resent) {
          p.resent = true;
          accounting.Count(Counter::kSyncResends);
          if (p.stage == Progress::Stage::kAwaitResample)
            SendControlBytes(member, sync_type, sync_bytes);
          else
            SendControlBytes(member, "Particles", p.particles_bytes);
        }
        if (silent > options.timeout) {
          DeclareDead(member, "no answer in the resampling handshake");
          p.stage = Progress::Stage::kDone;
        }
      }
    }
  }

  const grid::OccupancyGrid& Map(int slot) {
    Flush(static_cast<std::size_t>(slot));
    return container[static_cast<std::size_t>(slot)].map.grid();
  }

  std::vector<int> Split() const { return CurrentCounts(); }

  StatefulOptions options;
  std::vector<int> fixed_split;
  std::uint64_t run_id;
  mutable Accounting accounting;
  zmq::context_t context;
  zmq::socket_t pub, pull;
  std::uint32_t broadcast_port = 0, reply_port = 0;
  std::vector<std::unique_ptr<Member>> members;
  TaskPool local_pool;
  std::thread recipient;
  std::atomic<bool> stopping{false};
  std::uint64_t sequence = 0;  // envelopes sent by the main thread

  int particle_count = 0;
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  std::vector<ContainerSlot> container;
  std::vector<int> owners;      // member per slot, kLocalOwner for the main robot
  std::vector<int> announced;   // owners as the workers last heard them
  std::uint64_t next_step = 0;  // the step the next SensorData is for
  std::uint64_t steps = 0;
  std::vector<std::vector<int>> created_by;  // per step and slot: incarnation that processed it
  std::vector<char> indexed_after;           // per step: an IndexMessage followed it
  int next_incarnation = 0;
  std::uint64_t transfer_counter = 0;
  std::vector<int> joined_now;
  bool membership_changed = true;
  int steps_since_rebalance = 0;
  double local_rate = 0.0;
  std::string sync_type;
  std::string sync_bytes;  // the sync message of the current step, for resends

  // Shared with the recipient thread and the local pool.
  std::mutex mutex;
  std::condition_variable changed;
  bool in_step = false;
  std::uint64_t current_step = 0;
  bool step_match = true;
  std::shared_ptr<const StepScan> step_scan;
  std::vector<matching::MatchResult> results;
  std::vector<char> received;
  std::vector<int> step_owners;
  std::vector<filter::ParticleWork> step_work;  // what was sent: replies give poses from it
  std::size_t outstanding = 0;
  std::size_t local_count = 0, local_done = 0;
  Clock::time_point local_completed;
  std::deque<std::pair<int, Body>> inbox;
};

StatefulBackend::StatefulBackend(StatefulOptions options)
    : impl_(std::make_unique<Impl>(std::move(options))) {}
StatefulBackend::~StatefulBackend() = default;

void StatefulBackend::Start(int particle_count, const matching::MatcherOptions& matcher,
                            const grid::GridOptions& grid) {
  impl_->Start(particle_count, matcher, grid);
}

std::vector<matching::MatchResult> StatefulBackend::ProcessParticles(
    const filter::ScanStep& step, std::span<const filter::ParticleWork> work) {
  return impl_->ProcessParticles(step, work);
}

void StatefulBackend::Resample(std::span<const int> parents) { impl_->Resample(parents); }
const grid::OccupancyGrid& StatefulBackend::Map(int slot) { return impl_->Map(slot); }

nlohmann::json StatefulBackend::AccountingJson() const {
  nlohmann::json json = impl_->accounting.ToJson();
  json["run_id"] = impl_->run_id;
  json["split"] = impl_->Split();
  return json;
}

std::uint64_t StatefulBackend::run_id() const { return impl_->run_id; }
std::string StatefulBackend::ReplyEndpoint() const {
  return "tcp://127.0.0.1:" + std::to_string(impl_->reply_port);
}
std::vector<int> StatefulBackend::Split() const { return impl_->Split(); }

}  // namespace dgmap::transport
