#include "transport/distributed_backend.h"

#include <numeric>
#include <optional>
#include <stdexcept>
#include <unordered_set>

#include "transport/link.h"
#include "transport/stateful.h"

namespace dgmap::transport {
namespace {

using Clock = std::chrono::steady_clock;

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

class StatefulBackend final : public MainBackend, private ParticleStore {
 public:
  explicit StatefulBackend(StatefulOptions stateful_options)
      : MainBackend("stateful", stateful_options.endpoints, stateful_options.security,
                    stateful_options.limits, stateful_options.local_threads),
        options(std::move(stateful_options)),
        zap(options.security.links.curve() ? std::make_unique<security::ZapAuthenticator>(
                                                 context, options.security.links.allowed)
                                           : nullptr),
        pub(context, zmq::socket_type::pub, "stateful broadcast", options.limits, run_id_),
        pull(context, zmq::socket_type::pull, "stateful recipient", options.limits, run_id_),
        peers(options.endpoints.size(), PatchLedger::kNobody) {
    if (!options.split.empty() && options.split.size() != options.endpoints.size())
      throw std::invalid_argument("split has " + std::to_string(options.split.size()) +
                                  " counts for " + std::to_string(options.endpoints.size()) +
                                  " workers");
    if (zap) {  // the workers connect to these two: CURVE servers for the workers' keys
      pub.UseCurveServer(*zap, *options.security.links.own);
      pull.UseCurveServer(*zap, *options.security.links.own);
    }
    pub.Bind("tcp://*:*");
    pull.Bind("tcp://*:*");
    pub.Charge(&accounting, Accounting::kLocal);
    StartIdle(options.heartbeat);
  }

  ~StatefulBackend() override { Close(); }

  void Start(int particle_count, const matching::MatcherOptions& matcher_options,
             const grid::GridOptions& grid) override {
    const auto hold = Hold();
    if (std::accumulate(options.split.begin(), options.split.end(), 0) > particle_count)
      throw std::invalid_argument("the split hands out more than " +
                                  std::to_string(particle_count) + " particles");
    matcher = matcher_options;
    container.assign(static_cast<std::size_t>(particle_count), ContainerSlot{KeyedMap(grid), {}});
    wire::StartPackage start;
    SetOptions(start, matcher, grid);
    start.set_broadcast_port(EndpointPort(pub.LastEndpoint()));
    start.set_reply_port(EndpointPort(pull.LastEndpoint()));
    coordinator.emplace(static_cast<int>(controls.size()), options, accounting,
                        static_cast<ParticleStore&>(*this), start);
    coordinator->Start(particle_count, 0, Clock::now());
    JoinWorkers(options.join_wait);
    std::vector<int> identity(static_cast<std::size_t>(particle_count));
    std::iota(identity.begin(), identity.end(), 0);
    coordinator->BeginSync(std::move(identity), /*force_index=*/true, Clock::now());
    while (!coordinator->SyncDone()) Turn();
  }

  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& scan_step, std::span<const filter::ParticleWork> w) override {
    const auto hold = Hold();
    step_scan = std::make_shared<const StepScan>(
        StepScan{scan_step.sequence, *scan_step.scan, *scan_step.prepared});
    step_match = scan_step.match;
    work = w;
    accounting.Count(Counter::kRawScanAndParticleBytes,  // floats; x, y, θ, w
                     static_cast<double>(4 * scan_step.scan->ranges.size() + 32 * w.size()));
    coordinator->BeginStep(scan_step.sequence, scan_step.match, ToProto(*scan_step.scan), w,
                           Clock::now());
    while (!coordinator->StepDone()) Turn();
    return coordinator->EndStep(Clock::now());
  }

  void Resample(std::span<const int> parents) override {
    const auto hold = Hold();
    coordinator->BeginSync({parents.begin(), parents.end()}, false, Clock::now());
    while (!coordinator->SyncDone()) Turn();
  }
  const grid::OccupancyGrid& Map(int slot) override {
    const auto hold = Hold();
    Flush(static_cast<std::size_t>(slot));
    return container[static_cast<std::size_t>(slot)].map.grid();
  }

  void AddJson(nlohmann::json& json) const override {
    json["split"] = coordinator ? coordinator->Split() : std::vector<int>{};
  }

  std::string ReplyEndpoint() const override {
    return "tcp://127.0.0.1:" + std::to_string(EndpointPort(pull.LastEndpoint()));
  }

 private:
  // --- the loop ----------------------------------------------------------------------------------

  bool Live(std::size_t worker) const override {
    return coordinator && coordinator->live(static_cast<int>(worker));
  }

  // Between calls, on the idle thread: the heartbeat. What comes back (Pongs) is dropped: joins
  // and everything else wait for the next call.
  void IdleTurn() {
    if (!coordinator) return;
    coordinator->Heartbeat(Clock::now());
    Execute(coordinator->TakeOutput());
    for (Link& control : controls) control.Drain([](const Frame&) {});
  }

  void Turn(bool idle = false) override {
    if (idle) return IdleTurn();
    Execute(coordinator->TakeOutput());
    std::vector<zmq::pollitem_t> items{pull.PollItem(), inbox.PollItem()};
    for (Link& control : controls) items.push_back(control.PollItem());
    const Time now = Clock::now();
    const auto wait =
        std::min<Time::duration>(coordinator->NextTimer(now) - now, std::chrono::milliseconds(10));
    Poll(items, ran_task ? std::chrono::milliseconds(0)
                         : std::chrono::duration_cast<std::chrono::milliseconds>(wait));
    pull.Drain([this](const Frame& frame) {
      CheckSender(frame);
      coordinator->OnPushed(frame.envelope, frame.bytes, Clock::now());
    });
    for (std::size_t m = 0; m < controls.size(); ++m)
      controls[m].Drain([this, m](const Frame& frame) {
        if (frame.envelope.has_pong())
          coordinator->OnPong(static_cast<int>(m), frame.envelope.pong(), Clock::now());
        if (frame.envelope.has_busy()) coordinator->OnBusy(static_cast<int>(m));
      });
    inbox.RunAll();
    ran_task = pool->threads() == 0 && pool->RunOne();  // no local threads: rescues run here
    coordinator->Tick(Clock::now());
    Execute(coordinator->TakeOutput());
  }

  // CURVE: a pushed message counts only from the key of the worker that holds the member it
  // names (an allowed worker cannot forge another member's replies).
  void CheckSender(const Frame& frame) const {
    if (!zap) return;
    const auto sender = SenderOf(frame.envelope);
    if (!sender || sender->first >= options.security.worker_keys.size()) return;  // refused later
    if (frame.peer_key != options.security.worker_keys[sender->first].z85())
      throw DecodeError("a " + std::string(KindName(frame.envelope)) + " for member " +
                        std::to_string(sender->first) + " from key " + frame.peer_key +
                        ", which is not that member's worker");
  }

  void Execute(Coordinator::Output output) {
    for (int m : output.reopen) controls[static_cast<std::size_t>(m)].Reopen();
    for (auto& message : output.control)
      if (!controls[static_cast<std::size_t>(message.member)].Send(message.envelope))
        coordinator->OnSendFailed(message.member);
    for (auto& broadcast : output.broadcast)
      pub.Send(broadcast.envelope,
               broadcast.member == Coordinator::kAll
                   ? std::string(kAllTopic)
                   : MemberTopic(static_cast<std::uint32_t>(broadcast.member)),
               broadcast.charged);
    for (std::uint32_t slot : output.local)
      Offload(
          *pool, inbox,
          [this, slot, w = work[slot], scan = step_scan, match = step_match] {
            Flush(slot);
            ContainerSlot& entry = container[slot];
            const filter::ScanStep step{scan->step, &scan->scan, &scan->prepared, match};
            const matching::MatchResult result =
                filter::ProcessParticle(entry.map.grid(), step, w, matcher);
            entry.map.NameChanges(scan->step, slot);
            return result;
          },
          [this, slot](const matching::MatchResult& result, double busy) {
            coordinator->OnLocalResult(slot, result, busy, Clock::now());
          });
  }

  // --- the Particle Container --------------------------------------------------------------------

  // Registers the scans a worker registered and the container has not. Patches are named as a
  // worker names them: after the last step before each IndexMessage (and after the last
  // registration), so that the names in a Particles message are the ones the worker holds.
  void Flush(std::size_t slot) {
    ContainerSlot& entry = container[slot];
    for (std::size_t i = 0; i < entry.pending.size(); ++i) {
      const Registration& registration = entry.pending[i];
      const filter::ScanStep step{registration.step, &registration.scan->scan,
                                  &registration.scan->prepared, /*match=*/false};
      filter::ParticleWork at;
      at.predicted = registration.pose;
      filter::ProcessParticle(entry.map.grid(), step, at, matcher);
      if (indexed_after.contains(registration.step) || i + 1 == entry.pending.size())
        entry.map.NameChanges(registration.step, registration.slot);
    }
    accounting.Count(Counter::kLazyRegistrations, static_cast<double>(entry.pending.size()));
    entry.pending.clear();
  }

  void Accepted(int member, std::uint64_t step, std::uint32_t slot,
                const geometry::Pose2& pose) override {
    container[slot].pending.push_back({step, slot, pose, step_scan});
    ledger.Made(peers[static_cast<std::size_t>(member)], step, slot);
  }

  void Joined(int member) override {
    int& peer = peers[static_cast<std::size_t>(member)];
    ledger.Forget(peer);
    peer = ledger.NewPeer();
  }

  void Resample(std::span<const int> parents, std::span<const int> moving, bool indexed,
                std::uint64_t step) override {
    for (int parent : moving) Flush(static_cast<std::size_t>(parent));
    filter::ApplyParents(container, parents);
    if (indexed && step > 0) indexed_after.insert(step - 1);  // workers name their changes now
  }

  std::string Bundle(int member, const std::vector<std::uint32_t>& slots, const Resend& resend,
                     std::size_t& contents) override {
    BundleBuilder builder(ledger, peers[static_cast<std::size_t>(member)], resend);
    for (std::uint32_t slot : slots) {
      Flush(slot);
      const KeyedMap& map = container[slot].map;
      builder.Add(map.Table(), [&map]() -> const KeyedMap& { return map; });
    }
    contents = builder.contents();
    return CompressBundle(builder.Take());
  }

  StatefulOptions options;
  // CURVE: the ZAP handler, before every CURVE socket and destroyed after them (member order).
  std::unique_ptr<security::ZapAuthenticator> zap;
  Link pub, pull;
  std::optional<Coordinator> coordinator;
  PatchLedger ledger;
  std::vector<int> peers;  // each member's current peer in the ledger

  matching::MatcherOptions matcher;
  std::vector<ContainerSlot> container;
  std::unordered_set<std::uint64_t> indexed_after;  // steps an IndexMessage followed
  std::shared_ptr<const StepScan> step_scan;
  bool step_match = true;
  std::span<const filter::ParticleWork> work;
  bool ran_task = false;
};

}  // namespace

std::unique_ptr<DistributedBackend> MakeBackend(StatefulOptions options) {
  return std::make_unique<StatefulBackend>(std::move(options));
}

}  // namespace dgmap::transport
