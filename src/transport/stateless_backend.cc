#include "transport/distributed_backend.h"

#include <algorithm>

#include "grid/patch_pool.h"
#include "transport/link.h"
#include "transport/stateless.h"

namespace dgmap::transport {
namespace {

using Clock = std::chrono::steady_clock;

bool TableOrder(const PatchKey& a, const PatchKey& b) {
  return a.py != b.py ? a.py < b.py : a.px < b.px;
}

// A particle map as the main robot keeps it: the patches built so far, plus the changes that
// replies brought and that have not been applied yet. They are applied when the contents are
// needed (to send them to a worker that lacks them, to match here, for Map()), or when many have
// gathered: usually the same worker gets the particle again and needs only the names.
struct SlotMap {
  KeyedMap map;
  std::vector<PatchContent> pending;  // in arrival order
  // The peer that made this very map (its worker holds every patch of it), and at which step; a
  // slot that resampling gave another particle's map keeps the holder but not the step.
  int holder = PatchLedger::kNobody;
  std::optional<std::uint64_t> made_at;

  explicit SlotMap(const grid::GridOptions& options) : map(options) {}

  // Every patch's name, the pending changes included.
  std::vector<PatchKey> Table() const {
    std::vector<PatchKey> table = map.Table();
    for (const PatchContent& content : pending) {
      auto it = std::lower_bound(table.begin(), table.end(), content.key, TableOrder);
      if (it != table.end() && it->px == content.key.px && it->py == content.key.py) {
        *it = content.key;
      } else {
        table.insert(it, content.key);
      }
    }
    return table;
  }

  // Applies the pending changes, one copy per patch however many changes it has.
  const KeyedMap& Materialize() {
    std::stable_sort(pending.begin(), pending.end(),
                     [](const auto& a, const auto& b) { return TableOrder(a.key, b.key); });
    for (std::size_t i = 0; i < pending.size();) {
      const PatchKey first = pending[i].key;
      const std::shared_ptr<const grid::Patch>* base = map.Find(first.px, first.py);
      auto patch = base && *base ? grid::NewPatch(**base) : grid::NewPatch();
      PatchKey last = first;
      for (; i < pending.size() && pending[i].key.px == first.px && pending[i].key.py == first.py;
           ++i) {
        if (!pending[i].relative) *patch = grid::Patch{};
        for (const CellChange& change : pending[i].cells) patch->cells[change.index] = change.cell;
        last = pending[i].key;
      }
      map.Adopt(last, std::move(patch));
    }
    pending.clear();
    return map;
  }
};

class StatelessBackend final : public MainBackend {
 public:
  explicit StatelessBackend(StatelessOptions stateless_options)
      : MainBackend("stateless", stateless_options.endpoints, stateless_options.security,
                    stateless_options.limits, stateless_options.local_threads),
        options(std::move(stateless_options)),
        local_busy(static_cast<std::size_t>(std::max(0, options.local_threads)), false) {
    const RequesterTimes times{options.request_timeout, options.retry_interval, options.heartbeat,
                               options.pipeline_depth};
    for (std::size_t m = 0; m < options.endpoints.size(); ++m)
      remotes.push_back({static_cast<int>(m), options.endpoints[m], Requester(times), controls[m]});
    StartIdle(options.heartbeat);
  }

  ~StatelessBackend() override { Close(); }

  void Start(int particle_count, const matching::MatcherOptions& matcher_options,
             const grid::GridOptions& grid_options) override {
    const auto hold = Hold();
    matcher = matcher_options;
    SetOptions(options_package, matcher, grid_options);
    maps.assign(static_cast<std::size_t>(particle_count), SlotMap(grid_options));
    last_executor.assign(static_cast<std::size_t>(particle_count), -1);
    if (started) return;
    started = true;
    JoinWorkers(options.join_wait);
  }

  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& scan_step, std::span<const filter::ParticleWork> w) override {
    const auto hold = Hold();
    step = &scan_step;
    work = w;
    scan_proto = ToProto(*scan_step.scan);
    results.assign(work.size(), {});
    remaining = work.size();
    std::vector<int> preferred = last_executor;
    for (int& executor : preferred)
      if (executor >= 0 && executor < static_cast<int>(remotes.size()) &&
          !remotes[static_cast<std::size_t>(executor)].machine.live())
        executor = -1;
    queue.Begin(preferred, remotes.size() + local_busy.size());
    while (remaining > 0) Turn();
    step = nullptr;
    std::size_t live = 0;
    for (const SlotMap& slot_map : maps)
      live += slot_map.map.patch_count() + slot_map.pending.size();
    ledger.Prune(live, [this] {
      KeySet keys;
      for (const SlotMap& slot_map : maps)
        for (const PatchKey& key : slot_map.Table()) keys.insert(key);
      return keys;
    });
    return std::move(results);
  }

  void Resample(std::span<const int> parents) override {
    const auto hold = Hold();
    filter::ApplyParents(maps, parents);
    filter::ApplyParents(last_executor, parents);
    for (std::size_t slot = 0; slot < parents.size(); ++slot)
      if (parents[slot] != static_cast<int>(slot)) maps[slot].made_at.reset();
  }
  const grid::OccupancyGrid& Map(int slot) override {
    const auto hold = Hold();
    return maps[static_cast<std::size_t>(slot)].Materialize().grid();
  }

 private:
  struct Remote {
    int index;
    std::string endpoint;
    Requester machine;
    Link& link;
    int peer = PatchLedger::kNobody;
  };

  // --- the loop ----------------------------------------------------------------------------------

  bool Live(std::size_t worker) const override { return remotes[worker].machine.live(); }

  int Alive() const {
    int alive = static_cast<int>(local_busy.size());
    for (const Remote& remote : remotes) alive += remote.machine.live() ? 1 : 0;
    return alive;
  }

  // One turn: pings, time-outs and new requests; local work; then waiting for what comes back
  // (between calls, on the idle thread: the heartbeat, and no waiting).
  void Turn(bool idle = false) override {
    Time now = Clock::now();
    Time next = now + std::chrono::milliseconds(10);
    for (Remote& remote : remotes) {
      Drive(remote, now);
      next = std::min(next, remote.machine.NextTimer());
    }
    StartLocal();
    if (step != nullptr && Alive() == 0 && !queue.empty()) {
      // Nobody to give work to: the main thread matches by itself.
      const int slot = queue.Take(remotes.size(), 1, 1).front();
      const Time start = Clock::now();
      Finish(slot, ProcessLocal(slot), -1);
      accounting.Matched(Accounting::kLocal, 1, Seconds(Clock::now() - start));
      return;
    }
    std::vector<zmq::pollitem_t> items{inbox.PollItem()};
    for (Remote& remote : remotes) items.push_back(remote.link.PollItem());
    Poll(items, std::chrono::duration_cast<std::chrono::milliseconds>(
                    !idle ? std::max(next - Clock::now(), Time::duration{}) : Time::duration{}));
    for (Remote& remote : remotes)
      remote.link.Drain([&](Frame& frame) { OnMessage(remote, frame.envelope); },
                        [&] {  // garbage from the worker: do not trust it with more work now
                          if (remote.machine.live())
                            Fail(remote, "sent a message that is not valid");
                        });
    inbox.RunAll();
  }

  void Drive(Remote& remote, Time now) {
    if (remote.machine.WantsPing(now)) {
      wire::Envelope ping;
      ping.mutable_ping()->set_nonce(static_cast<std::uint64_t>(remote.index));
      remote.machine.Pinged(now, remote.link.Send(ping));
    }
    if (remote.machine.Expired(now)) Fail(remote, "did not answer in time");
    while (step != nullptr && remote.machine.HasRoom()) {
      std::vector<int> slots =
          queue.Take(static_cast<std::size_t>(remote.index), BatchLimit(), Alive());
      if (slots.empty()) break;
      const std::uint64_t id = SendPackage(remote, slots, {});
      if (id == 0) {
        for (int slot : slots) queue.GiveBack(slot);
        Fail(remote, "could not be reached");
        break;
      }
      remote.machine.Sent(std::move(slots), id, now);
    }
  }

  void OnMessage(Remote& remote, const wire::Envelope& envelope) {
    if (envelope.has_pong() && remote.machine.OnPong()) Joined(remote);
    if (!envelope.has_pong() && step != nullptr) OnReply(remote, envelope);
  }

  void OnReply(Remote& remote, const wire::Envelope& reply) {
    const Requester::Answer answer = remote.machine.OnReply(reply, step->sequence);
    switch (answer.verdict) {
      case Requester::Verdict::kIgnore:
        return;
      case Requester::Verdict::kFail:
        return Fail(remote, "sent a reply that does not fit its request");
      case Requester::Verdict::kBusy:
        accounting.Count(Counter::kWorkerBusy);
        return Fail(remote, "is busy");
      case Requester::Verdict::kResend:
        return SendAgain(remote, *answer.request, reply.missing_patches(), answer.retry);
      case Requester::Verdict::kAccept:
        if (!Guarded(remote.link.name(),
                     [&] { Apply(remote, *answer.request, reply.work_reply()); }))
          Fail(remote, "sent patches that do not fit its request");
    }
  }

  void Joined(Remote& remote) {
    ledger.Forget(remote.peer);
    remote.peer = ledger.NewPeer();  // it may be a new process with an empty cache
    accounting.Count(Counter::kWorkerJoins);
    spdlog::info("stateless: worker {} is answering", remote.endpoint);
  }

  // Every slot in flight goes back to the queue for another executor.
  void Fail(Remote& remote, const char* why) {
    const std::vector<int> slots = remote.machine.Fail(Clock::now());
    for (int slot : slots) queue.GiveBack(slot);
    accounting.Count(Counter::kWorkerFailures);
    spdlog::warn("stateless: worker {} {}: its {} particle(s) go to another worker",
                 remote.endpoint, why, slots.size());
    remote.link.Reopen();  // Lazy Pirate: a late reply cannot be taken for a new one
  }

  // --- messages ----------------------------------------------------------------------------------

  int BatchLimit() const {
    if (options.batch > 0) return options.batch;
    // Enough particles per package to amortise a message, few enough to balance the load.
    return std::clamp(
        static_cast<int>(maps.size()) / (6 * std::max(1, static_cast<int>(remotes.size()))), 1, 8);
  }

  // The WorkPackage of `slots` for the remote's worker; its envelope sequence, 0 if not sent.
  std::uint64_t SendPackage(Remote& remote, const std::vector<int>& slots, const Resend& resend) {
    wire::Envelope envelope;
    wire::WorkPackage& package = *envelope.mutable_work_package() = options_package;
    package.set_step(step->sequence);
    package.set_match(step->match);
    *package.mutable_scan() = scan_proto;
    BundleBuilder builder(ledger, remote.peer, resend);
    std::vector<filter::ParticleWork> chosen;
    for (int slot : slots) {
      SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
      package.add_slot(static_cast<std::uint32_t>(slot));
      chosen.push_back(work[static_cast<std::size_t>(slot)]);
      const bool held = resend.again.empty() && !resend.everything &&
                        remote.peer != PatchLedger::kNobody && slot_map.holder == remote.peer;
      if (held && slot_map.made_at && *slot_map.made_at != ~std::uint64_t{0}) {
        builder.AddEmpty();  // "the map you made for this slot at step s": s + 1
        package.add_base(*slot_map.made_at + 1);
        continue;
      }
      builder.Add(
          slot_map.Table(), [&slot_map]() -> const KeyedMap& { return slot_map.Materialize(); },
          held);
      package.add_base(0);
    }
    AddWork(chosen, package.mutable_predicted(), package.mutable_noise());
    const std::size_t contents = builder.contents();
    package.set_patches(CompressBundle(builder.Take()));
    if (!remote.link.Send(envelope)) return 0;
    accounting.Count(Counter::kPatchesSent, static_cast<double>(contents));
    accounting.Count(Counter::kWorkPackages);
    const auto every = static_cast<std::uint64_t>(std::max(options.full_map_sample_every, 0));
    if (every > 0 && envelope.sequence() % every == 0) SampleFullMap(slots.front());
    return envelope.sequence();
  }

  // What sending the whole map would cost (the paper's comparison).
  void SampleFullMap(int slot) {
    const KeyedMap& map = maps[static_cast<std::size_t>(slot)].Materialize();
    const Resend everything{{}, true};
    BundleBuilder builder(ledger, PatchLedger::kNobody, everything);
    builder.Add(map.Table(), [&map]() -> const KeyedMap& { return map; });
    accounting.Count(Counter::kFullMapSamples);
    accounting.Count(Counter::kFullMapSampleBytes,
                     static_cast<double>(CompressBundle(builder.Take()).size()));
  }

  // The worker lost patches we thought it had (evicted, or restarted): send them (the rule of
  // patch_sync.h says how much).
  void SendAgain(Remote& remote, Request& request, const wire::MissingPatches& missing,
                 Retry retry) {
    accounting.Count(Counter::kMissingPatchRounds);
    if (missing.need_table_size() > 0) accounting.Count(Counter::kBaseMapsRefused);
    const Resend resend = Resend::For(missing.patches(), retry);
    for (int slot : request.slots)
      maps[static_cast<std::size_t>(slot)].holder = PatchLedger::kNobody;
    const std::uint64_t id = SendPackage(remote, request.slots, resend);
    if (id == 0) return Fail(remote, "could not be reached");
    remote.machine.Resent(request, id, Clock::now());
  }

  void Apply(Remote& remote, const Request& request, const wire::WorkReply& reply) {
    PatchBundle changed;
    if (!reply.changed_patches().empty())
      changed = DecompressBundle(reply.changed_patches(), options.limits);
    if (!changed.maps.empty()) throw DecodeError("work_reply.changed_patches: patch tables");
    for (const PatchContent& content : changed.contents)
      if (content.key.sequence != step->sequence ||
          std::find(request.slots.begin(), request.slots.end(), content.key.slot) ==
              request.slots.end())
        throw DecodeError("a WorkReply whose patches are named for other particles or steps");
    for (int slot : request.slots) {
      SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
      if (reply.has_bounds()) slot_map.map.Reserve(FromProto(reply.bounds()));
      slot_map.holder = remote.peer;
      slot_map.made_at = step->sequence;
      ledger.Made(remote.peer, step->sequence, static_cast<std::uint32_t>(slot));
    }
    for (PatchContent& content : changed.contents) {
      SlotMap& slot_map = maps[content.key.slot];
      slot_map.pending.push_back(std::move(content));
      // Bound what waits: apply (one copy per patch) once a few scans' changes have gathered.
      if (slot_map.pending.size() > options.pending_changes) slot_map.Materialize();
    }
    for (int i = 0; i < reply.slot_size(); ++i)
      Finish(static_cast<int>(reply.slot(i)), ResultAt(reply, i), remote.index);
    accounting.Matched(remote.index, static_cast<std::size_t>(reply.slot_size()),
                       reply.load().busy_seconds());
    accounting.Load(remote.index, reply.load());
    accounting.Count(
        Counter::kNetworkWaitSeconds,
        std::max(0.0, Seconds(Clock::now() - request.sent) - reply.load().busy_seconds()));
    remote.machine.Completed(request);
  }

  // --- local work --------------------------------------------------------------------------------

  matching::MatchResult ProcessLocal(int slot) {
    SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
    slot_map.Materialize();
    const matching::MatchResult result = filter::ProcessParticle(
        slot_map.map.grid(), *step, work[static_cast<std::size_t>(slot)], matcher);
    slot_map.map.NameChanges(step->sequence, static_cast<std::uint32_t>(slot));
    slot_map.holder = PatchLedger::kNobody;  // no worker has the new patches
    slot_map.made_at.reset();
    return result;
  }

  void StartLocal() {
    for (std::size_t j = 0; step != nullptr && j < local_busy.size(); ++j) {
      if (local_busy[j]) continue;
      const int executor = static_cast<int>(remotes.size() + j);
      const std::vector<int> slots = queue.Take(static_cast<std::size_t>(executor), 1, Alive());
      if (slots.empty()) return;
      local_busy[j] = true;
      const int slot = slots.front();
      Offload(
          *pool, inbox, [this, slot] { return ProcessLocal(slot); },
          [this, slot, executor, j](const matching::MatchResult& result, double busy) {
            local_busy[j] = false;
            accounting.Matched(Accounting::kLocal, 1, busy);
            Finish(slot, result, executor);
          });
    }
  }

  void Finish(int slot, const matching::MatchResult& result, int executor) {
    results[static_cast<std::size_t>(slot)] = result;
    last_executor[static_cast<std::size_t>(slot)] = executor;
    --remaining;
  }

  StatelessOptions options;
  std::vector<Remote> remotes;
  bool started = false;
  PatchLedger ledger;
  WorkQueue queue;

  matching::MatcherOptions matcher;
  wire::WorkPackage options_package;  // the matcher's and the grid's options
  std::vector<SlotMap> maps;
  std::vector<int> last_executor;  // who matched each slot (or its parent) last

  const filter::ScanStep* step = nullptr;  // during ProcessParticles
  std::span<const filter::ParticleWork> work;
  wire::LaserScan scan_proto;
  std::vector<matching::MatchResult> results;
  std::size_t remaining = 0;

  std::vector<bool> local_busy;
};

}  // namespace

std::unique_ptr<DistributedBackend> MakeBackend(StatelessOptions options) {
  return std::make_unique<StatelessBackend>(std::move(options));
}

}  // namespace dgmap::transport
