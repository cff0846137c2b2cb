#include "transport/stateless_backend.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>
#include <thread>
#include <unordered_set>

#include "grid/patch_pool.h"
#include "transport/accounting.h"
#include "transport/keyed_map.h"
#include "transport/sockets.h"

namespace dgmap::transport {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

using KeySet = std::unordered_set<PatchKey, PatchKeyHash>;

bool TableOrder(const PatchKey& a, const PatchKey& b) {
  return a.py != b.py ? a.py < b.py : a.px < b.px;
}

// A particle map as the main robot keeps it in Stateless mode: the patches built so far, plus the
// changes that replies brought and that have not been applied yet. They are applied when the
// contents are needed (to send them to a worker that lacks them, to match here, for Map()), or
// when many have gathered: usually the same worker gets the particle again and needs only the
// names, so most replies cost no patch copies here.
struct SlotMap {
  KeyedMap map;
  std::vector<PatchContent> pending;  // in arrival order
  // The requester that last matched this map (and its incarnation): its worker then holds every
  // patch of it, and the next WorkPackage to it needs no belief look-ups at all.
  int holder = -1;
  std::uint64_t holder_incarnation = 0;
  // The step at which the holder made this very map (its last WorkReply for this slot): the next
  // WorkPackage to it then names no patch at all, only that base. Not valid for a slot that
  // resampling gave another particle's map (the worker's last map of the slot is the old one).
  std::optional<std::uint64_t> holder_made_at;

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
  void Materialize() {
    if (pending.empty()) return;
    std::vector<std::size_t> order(pending.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      return TableOrder(pending[a].key, pending[b].key);
    });
    for (std::size_t i = 0; i < order.size();) {
      const PatchKey first = pending[order[i]].key;
      const std::shared_ptr<const grid::Patch>* base = map.Find(first.px, first.py);
      auto patch = base && *base ? grid::NewPatch(**base) : grid::NewPatch();
      PatchKey last = first;
      for (; i < order.size() && pending[order[i]].key.px == first.px &&
             pending[order[i]].key.py == first.py;
           ++i) {
        const PatchContent& content = pending[order[i]];
        if (!content.relative) *patch = grid::Patch{};
        for (const CellChange& change : content.cells) patch->cells[change.index] = change.cell;
        last = content.key;
      }
      map.Adopt(last, std::move(patch));
    }
    pending.clear();
  }
};

}  // namespace

struct StatelessBackend::Impl {
  struct Requester {
    int index = 0;
    bool remote = false;
    std::string endpoint;
    zmq::socket_t socket;
    KeySet believed;                // patches its worker is believed to hold
    std::uint64_t incarnation = 0;  // counts the times its worker (re)appeared
    std::atomic<bool> alive{false};
    std::thread thread;
  };

  explicit Impl(StatelessOptions stateless_options)
      : options(std::move(stateless_options)),
        run_id(FreshIdentifier()),
        accounting("stateless", options.endpoints) {
    for (std::size_t i = 0; i < options.endpoints.size(); ++i) {
      auto requester = std::make_unique<Requester>();
      requester->index = static_cast<int>(i);
      requester->remote = true;
      requester->endpoint = options.endpoints[i];
      requesters.push_back(std::move(requester));
    }
    for (int i = 0; i < options.local_threads; ++i) {
      auto requester = std::make_unique<Requester>();
      requester->index = static_cast<int>(requesters.size());
      requester->alive = true;
      requesters.push_back(std::move(requester));
    }
    queues.resize(requesters.size() + 1);  // the last one is everybody's
  }

  ~Impl() {
    {
      std::lock_guard lock(mutex);
      stopping = true;
    }
    work_ready.notify_all();
    for (auto& requester : requesters)
      if (requester->thread.joinable()) requester->thread.join();
  }

  void Start(int particle_count, const matching::MatcherOptions& matcher_options,
             const grid::GridOptions& grid_options) {
    matcher = matcher_options;
    grid = grid_options;
    maps.assign(static_cast<std::size_t>(particle_count), SlotMap(grid));
    last_processor.assign(static_cast<std::size_t>(particle_count), -1);
    if (started) return;
    started = true;
    for (auto& requester : requesters) {
      if (!requester->remote) {
        requester->thread = std::thread([this, r = requester.get()] { LocalLoop(*r); });
        continue;
      }
      Reconnect(*requester);
      requester->thread = std::thread([this, r = requester.get()] { RemoteLoop(*r); });
    }
    // Give workers that are already running the chance to take part from the first scan.
    const auto deadline = Clock::now() + options.join_wait;
    while (Clock::now() < deadline && !AllRemoteAlive())
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }

  bool AllRemoteAlive() const {
    for (const auto& requester : requesters)
      if (requester->remote && !requester->alive) return false;
    return true;
  }

  bool AnyAlive() const {
    for (const auto& requester : requesters)
      if (requester->alive) return true;
    return false;
  }

  std::vector<matching::MatchResult> ProcessParticles(
      const filter::ScanStep& scan_step, std::span<const filter::ParticleWork> particle_work) {
    std::unique_lock lock(mutex);
    step = &scan_step;
    work = particle_work;
    results.assign(work.size(), {});
    remaining = work.size();
    for (auto& queue : queues) queue.clear();
    for (std::size_t slot = 0; slot < work.size(); ++slot) {
      // The requester that matched the particle's parent last: its worker holds the patches.
      const int preferred = last_processor[slot];
      const bool usable = preferred >= 0 && requesters[static_cast<std::size_t>(preferred)]->alive;
      queues[usable ? static_cast<std::size_t>(preferred) : queues.size() - 1].push_back(
          static_cast<int>(slot));
    }
    ++generation;
    work_ready.notify_all();
    while (remaining > 0) {
      done.wait_for(lock, std::chrono::milliseconds(20));
      // No worker reachable and no local requesters: the main thread matches by itself.
      while (remaining > 0 && !AnyAlive()) {
        const std::optional<int> slot = PopLocked(queues.size() - 1);
        if (!slot) break;
        lock.unlock();
        const matching::MatchResult result = ProcessLocal(*slot);
        lock.lock();
        Finish(*slot, result, -1);
      }
    }
    step = nullptr;
    PruneBeliefs();
    return std::move(results);
  }

  void Resample(std::span<const int> parents) {
    filter::ApplyParents(maps, parents);
    filter::ApplyParents(last_processor, parents);
    for (std::size_t slot = 0; slot < parents.size(); ++slot)
      if (parents[slot] != static_cast<int>(slot)) maps[slot].holder_made_at.reset();
  }

  // --- the queue -------------------------------------------------------------------------------

  // Own queue first, then the shared one, then steal from the back of the longest.
  std::optional<int> PopLocked(std::size_t own) {
    auto take_front = [](std::deque<int>& queue) {
      const int slot = queue.front();
      queue.pop_front();
      return slot;
    };
    if (own < queues.size() && !queues[own].empty()) return take_front(queues[own]);
    if (!queues.back().empty()) return take_front(queues.back());
    std::size_t longest = queues.size();
    for (std::size_t i = 0; i < queues.size(); ++i)
      if (!queues[i].empty() &&
          (longest == queues.size() || queues[i].size() > queues[longest].size()))
        longest = i;
    if (longest == queues.size()) return std::nullopt;
    const int slot = queues[longest].back();
    queues[longest].pop_back();
    return slot;
  }

  void Finish(int slot, const matching::MatchResult& result, int processor) {
    results[static_cast<std::size_t>(slot)] = result;
    last_processor[static_cast<std::size_t>(slot)] = processor;
    if (--remaining == 0) done.notify_all();
  }

  void GiveBack(int slot) {
    std::lock_guard lock(mutex);
    queues.back().push_front(slot);
    work_ready.notify_all();
    done.notify_all();
  }

  // Waits for a slot of the current step; nothing when stopping or after `wait`.
  std::optional<int> NextSlot(Requester& requester, std::uint64_t& seen_generation,
                              std::chrono::milliseconds wait) {
    std::vector<int> slots = NextSlots(requester, seen_generation, wait, 1);
    if (slots.empty()) return std::nullopt;
    return slots.front();
  }

  // Up to `most` slots at once, fewer as the queue empties (guided self-scheduling: big batches
  // while there is much to do, single particles at the end so that no worker idles long).
  std::vector<int> NextSlots(Requester& requester, std::uint64_t& seen_generation,
                             std::chrono::milliseconds wait, int most) {
    std::unique_lock lock(mutex);
    const auto has_work = [&] {
      if (stopping || step == nullptr) return stopping.load();
      for (const auto& queue : queues)
        if (!queue.empty()) return true;
      return false;
    };
    work_ready.wait_for(lock, wait, has_work);
    std::vector<int> slots;
    if (stopping || step == nullptr) return slots;
    seen_generation = generation;
    std::size_t queued = 0;
    for (const auto& queue : queues) queued += queue.size();
    int alive = 0;
    for (const auto& r : requesters) alive += r->alive ? 1 : 0;
    const int share = static_cast<int>(queued / (2 * static_cast<std::size_t>(std::max(alive, 1))));
    const int count = std::clamp(share, 1, std::max(most, 1));
    while (static_cast<int>(slots.size()) < count) {
      const std::optional<int> slot = PopLocked(static_cast<std::size_t>(requester.index));
      if (!slot) break;
      slots.push_back(*slot);
    }
    return slots;
  }

  // --- local requesters ------------------------------------------------------------------------

  matching::MatchResult ProcessLocal(int slot) {
    const auto start = Clock::now();
    SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
    slot_map.Materialize();
    const matching::MatchResult result = filter::ProcessParticle(
        slot_map.map.grid(), *step, work[static_cast<std::size_t>(slot)], matcher);
    slot_map.map.NameChanges(step->sequence, static_cast<std::uint32_t>(slot));
    slot_map.holder = -1;  // no worker has the new patches
    slot_map.holder_made_at.reset();
    accounting.Matched(Accounting::kLocal, 1, SecondsSince(start));
    return result;
  }

  void LocalLoop(Requester& requester) {
    std::uint64_t generation_seen = 0;
    while (!stopping) {
      const std::optional<int> slot =
          NextSlot(requester, generation_seen, std::chrono::milliseconds(100));
      if (!slot) continue;
      const matching::MatchResult result = ProcessLocal(*slot);
      std::lock_guard lock(mutex);
      Finish(*slot, result, requester.index);
    }
  }

  // --- remote requesters -----------------------------------------------------------------------

  void Reconnect(Requester& requester) {
    requester.socket = OpenSocket(context, zmq::socket_type::dealer, options.limits);
    // A request to a worker that is not connected fails at once instead of waiting in a queue.
    requester.socket.set(zmq::sockopt::immediate, 1);
    requester.socket.connect(requester.endpoint);
  }

  Envelope MakeEnvelope(Body body) {
    return {kProtocolVersion, run_id, ++sequence, std::move(body)};
  }

  bool SendTo(Requester& requester, const Envelope& envelope) {
    const std::string bytes = Encode(envelope);
    if (!SendFrame(requester.socket, bytes)) return false;
    accounting.Sent(requester.index, BodyName(envelope.body), bytes.size());
    return true;
  }

  // Pings the worker until it answers or `wait` is over.
  bool Probe(Requester& requester, std::chrono::milliseconds wait) {
    const auto deadline = Clock::now() + wait;
    const Envelope ping = MakeEnvelope(Ping{sequence.load()});
    bool sent = false;
    while (Clock::now() < deadline && !stopping) {
      if (!sent) sent = SendTo(requester, ping);
      if (!sent) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));  // not connected yet
        continue;
      }
      auto parts = ReceiveParts(requester.socket, std::chrono::milliseconds(20));
      if (!parts || parts->size() != 1) continue;
      std::optional<Envelope> reply =
          Decode(parts->front().data(), parts->front().size(), options.limits, run_id,
                 "stateless requester " + requester.endpoint);
      if (reply && std::holds_alternative<Pong>(reply->body)) {
        accounting.Received(requester.index, "Pong", parts->front().size());
        return true;
      }
    }
    return false;
  }

  // A request on its way: its particles and the envelope sequence that names it.
  struct InFlight {
    std::vector<int> slots;
    std::uint64_t request = 0;
    Clock::time_point sent;
    int attempts = 0;
  };

  int BatchLimit() const {
    if (options.batch > 0) return options.batch;
    // Enough particles per package to amortise a message, few enough to balance the load.
    int remote = 0;
    for (const auto& requester : requesters) remote += requester->remote ? 1 : 0;
    return std::clamp(static_cast<int>(maps.size()) / (6 * std::max(remote, 1)), 1, 8);
  }

  void RemoteLoop(Requester& requester) {
    std::uint64_t generation_seen = 0;
    std::vector<InFlight> flight;
    int failures = 0;
    while (!stopping) {
      if (!requester.alive) {
        // Paranoid Pirate's back-off: a worker that keeps failing is tried less and less often.
        const auto backoff = options.retry_interval * (1 << std::min(std::max(failures - 1, 0), 5));
        if (failures > 0) {
          std::unique_lock lock(mutex);
          work_ready.wait_for(lock, backoff, [this] { return stopping.load(); });
        }
        if (stopping) break;
        if (!Probe(requester, options.retry_interval)) continue;
        requester.alive = true;
        requester.believed.clear();  // it may be a new process with an empty cache
        ++requester.incarnation;
        spdlog::info("stateless: worker {} is answering", requester.endpoint);
        accounting.Count("worker_joins");
        work_ready.notify_all();
      }
      // Keep `pipeline_depth` requests at the worker, so that it starts the next particles while
      // the reply to the last ones travels and is applied here.
      while (static_cast<int>(flight.size()) < options.pipeline_depth) {
        std::vector<int> slots = NextSlots(
            requester, generation_seen,
            flight.empty() ? std::chrono::milliseconds(100) : std::chrono::milliseconds(0),
            BatchLimit());
        if (slots.empty()) break;
        InFlight request{std::move(slots), 0, Clock::now(), 0};
        const bool sent = SendPackage(requester, request, {});
        flight.push_back(std::move(request));
        if (!sent) {
          Fail(requester, flight, "could not be reached");
          ++failures;
          break;
        }
      }
      if (flight.empty() || !requester.alive) continue;
      if (!AwaitReply(requester, flight)) {
        Fail(requester, flight, "did not answer in time");
        ++failures;
      } else {
        failures = 0;
      }
    }
    for (const InFlight& request : flight)
      for (int slot : request.slots) GiveBack(slot);
  }

  // Every particle in flight goes back to the queue for another requester.
  void Fail(Requester& requester, std::vector<InFlight>& flight, const char* why) {
    requester.alive = false;
    accounting.Count("worker_failures");
    std::size_t particles = 0;
    for (const InFlight& request : flight) {
      particles += request.slots.size();
      for (int slot : request.slots) GiveBack(slot);
    }
    spdlog::warn("stateless: worker {} {}: its {} particle(s) go to another worker",
                 requester.endpoint, why, particles);
    flight.clear();
    // Lazy Pirate: a fresh socket, so that a late reply cannot be taken for a new one.
    Reconnect(requester);
  }

  // Sends the WorkPackage of `request.slots` (again, with `force` sent along whatever the worker
  // is believed to hold) under a new sequence number.
  bool SendPackage(Requester& requester, InFlight& request, const KeySet& force) {
    WorkPackage package = MakePackage(requester, request.slots, force);
    const std::size_t sent_contents = package.patches.contents.size();
    // Believed from now on: the next package need not carry them again, and a worker that lost
    // them says so (MissingPatches).
    for (const PatchContent& content : package.patches.contents)
      requester.believed.insert(content.key);
    const Envelope envelope = MakeEnvelope(std::move(package));
    request.request = envelope.sequence;
    request.sent = Clock::now();
    if (!SendTo(requester, envelope)) return false;
    accounting.Count("patches_sent", static_cast<double>(sent_contents));
    accounting.Count("work_packages");
    if (options.full_map_sample_every > 0 &&
        envelope.sequence % static_cast<std::uint64_t>(options.full_map_sample_every) == 0)
      SampleFullMap(request.slots.front());
    return true;
  }

  // Waits for the answer to one of the requests in flight and handles it; false when the worker
  // failed us (time out, garbage, a reply that does not fit).
  bool AwaitReply(Requester& requester, std::vector<InFlight>& flight) {
    const std::string where = "stateless requester " + requester.endpoint;
    for (;;) {
      Clock::time_point deadline = flight.front().sent;
      for (const InFlight& request : flight) deadline = std::min(deadline, request.sent);
      deadline += options.request_timeout;
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
      if (left.count() <= 0 || stopping) return false;
      auto parts = ReceiveParts(requester.socket, left);
      if (!parts) continue;  // the deadline is checked above
      if (parts->size() != 1) {
        LogRejected(where, "a multi-part reply");
        return false;
      }
      std::optional<Envelope> reply =
          Decode(parts->front().data(), parts->front().size(), options.limits, run_id, where);
      if (!reply) return false;  // garbage from the worker: do not trust it with more work now
      accounting.Received(requester.index, BodyName(reply->body), parts->front().size());
      const std::uint64_t answers = std::holds_alternative<WorkReply>(reply->body)
                                        ? std::get<WorkReply>(reply->body).request
                                    : std::holds_alternative<MissingPatches>(reply->body)
                                        ? std::get<MissingPatches>(reply->body).request
                                        : 0;
      auto request = std::find_if(flight.begin(), flight.end(),
                                  [&](const InFlight& r) { return r.request == answers; });
      if (request == flight.end()) continue;  // late or duplicate: not for a request in flight
      if (auto* missing = std::get_if<MissingPatches>(&reply->body)) {
        // The worker lost patches we thought it had (evicted, or restarted): send them.
        accounting.Count("missing_patch_rounds");
        KeySet force;
        for (const PatchKey& key : missing->patches) {
          requester.believed.erase(key);
          force.insert(key);
        }
        // (A base map it lacks, too: the resend names every patch.)
        if (!missing->need_table.empty()) accounting.Count("base_maps_refused");
        for (int slot : request->slots) maps[static_cast<std::size_t>(slot)].holder = -1;
        if (++request->attempts > 3) return false;
        return SendPackage(requester, *request, force);
      }
      WorkReply& work_reply = std::get<WorkReply>(reply->body);
      if (!ApplyReply(requester, request->slots, work_reply)) return false;
      const double round_trip = SecondsSince(request->sent);
      flight.erase(request);
      accounting.Matched(requester.index, work_reply.results.size(), work_reply.load.busy_seconds);
      accounting.Load(requester.index, work_reply.load);
      accounting.Count("network_wait_seconds",
                       std::max(0.0, round_trip - work_reply.load.busy_seconds));
      std::lock_guard lock(mutex);
      for (const ParticleResult& particle : work_reply.results)
        Finish(static_cast<int>(particle.slot), particle.result, requester.index);
      return true;
    }
  }

  WorkPackage MakePackage(Requester& requester, const std::vector<int>& slots,
                          const KeySet& also_send) {
    WorkPackage package;
    package.step = step->sequence;
    package.match = step->match;
    package.matcher = matcher;
    package.grid = grid;
    package.scan = *step->scan;
    KeySet included;  // particles of one package often share patches: send each once
    for (int slot : slots) {
      SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
      package.slots.push_back(static_cast<std::uint32_t>(slot));
      package.work.push_back(work[static_cast<std::size_t>(slot)]);
      const bool holds_all = also_send.empty() && slot_map.holder == requester.index &&
                             slot_map.holder_incarnation == requester.incarnation;
      if (holds_all && slot_map.holder_made_at) {
        // The worker made this map: name it by its step instead of by its patches.
        package.patches.maps.emplace_back();
        package.bases.push_back(*slot_map.holder_made_at + 1);
        continue;
      }
      package.patches.maps.push_back(slot_map.Table());
      package.bases.push_back(0);
      if (holds_all) continue;
      std::vector<PatchKey> lacking;
      for (const PatchKey& key : package.patches.maps.back())
        if ((!requester.believed.contains(key) || also_send.contains(key)) &&
            !included.contains(key))
          lacking.push_back(key);
      if (lacking.empty()) continue;
      slot_map.Materialize();  // the contents are needed now
      for (const PatchKey& key : lacking) {
        const std::shared_ptr<const grid::Patch>* patch = slot_map.map.Find(key.px, key.py);
        if (patch == nullptr || !*patch || !included.insert(key).second) continue;
        package.patches.contents.push_back(DiffPatch(nullptr, **patch, key, /*relative=*/false));
      }
    }
    return package;
  }

  void SampleFullMap(int slot) {
    SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
    slot_map.Materialize();
    PatchBundle bundle;
    bundle.maps.push_back(slot_map.map.Table());
    slot_map.map.ForEachPatch(
        [&](const PatchKey& key, const std::shared_ptr<const grid::Patch>& patch) {
          bundle.contents.push_back(DiffPatch(nullptr, *patch, key, false));
        });
    accounting.Count("full_map_samples");
    accounting.Count("full_map_sample_bytes", static_cast<double>(CompressBundle(bundle).size()));
  }

  bool ApplyReply(Requester& requester, const std::vector<int>& slots, const WorkReply& reply) {
    const std::string where = "stateless requester " + requester.endpoint;
    auto in_batch = [&](std::uint32_t slot) {
      return std::find(slots.begin(), slots.end(), static_cast<int>(slot)) != slots.end();
    };
    bool fits =
        step != nullptr && reply.step == step->sequence && reply.results.size() == slots.size();
    for (std::size_t i = 0; fits && i < reply.results.size(); ++i) {
      fits = in_batch(reply.results[i].slot);
      for (std::size_t j = 0; fits && j < i; ++j)
        fits = reply.results[j].slot != reply.results[i].slot;
    }
    if (!fits) {
      LogRejected(where, "a WorkReply for other particles or another step");
      return false;
    }
    for (const PatchContent& content : reply.changed) {
      if (content.key.sequence != step->sequence || !in_batch(content.key.slot)) {
        LogRejected(where,
                    "a WorkReply whose patches are named for other particles or another step");
        return false;
      }
    }
    for (int slot : slots) {
      SlotMap& slot_map = maps[static_cast<std::size_t>(slot)];
      if (reply.bounds) slot_map.map.Reserve(*reply.bounds);
      slot_map.holder = requester.index;
      slot_map.holder_incarnation = requester.incarnation;
      slot_map.holder_made_at = reply.step;
    }
    for (const PatchContent& content : reply.changed) {
      SlotMap& slot_map = maps[content.key.slot];
      slot_map.pending.push_back(content);
      requester.believed.insert(content.key);  // the worker made it and keeps it
      // Bound what waits: apply (one copy per patch) once a few scans' changes have gathered.
      if (slot_map.pending.size() > options.pending_changes) slot_map.Materialize();
    }
    return true;
  }

  // Beliefs about patches no map holds any more are useless: drop them now and then.
  void PruneBeliefs() {
    std::size_t live = 0;
    for (const SlotMap& slot_map : maps)
      live += slot_map.map.patch_count() + slot_map.pending.size();
    for (auto& requester : requesters) {
      if (requester->believed.size() <= 4 * live + 4096) continue;
      KeySet kept;
      for (const SlotMap& slot_map : maps)
        for (const PatchKey& key : slot_map.Table())
          if (requester->believed.contains(key)) kept.insert(key);
      requester->believed = std::move(kept);
    }
  }

  StatelessOptions options;
  std::uint64_t run_id;
  mutable Accounting accounting;
  zmq::context_t context;
  std::atomic<std::uint64_t> sequence{0};
  bool started = false;

  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  std::vector<SlotMap> maps;
  std::vector<int> last_processor;  // requester that matched each slot (or its parent) last

  std::vector<std::unique_ptr<Requester>> requesters;
  std::mutex mutex;
  std::condition_variable work_ready;
  std::condition_variable done;
  std::vector<std::deque<int>> queues;  // per requester, and a last one for anybody
  const filter::ScanStep* step = nullptr;
  std::span<const filter::ParticleWork> work;
  std::vector<matching::MatchResult> results;
  std::size_t remaining = 0;
  std::uint64_t generation = 0;
  std::atomic<bool> stopping{false};
};

StatelessBackend::StatelessBackend(StatelessOptions options)
    : impl_(std::make_unique<Impl>(std::move(options))) {}

StatelessBackend::~StatelessBackend() {
  // The requester threads own the sockets: stop them first, then tell the workers they may forget
  // this run's patches (best effort, nobody waits).
  {
    std::lock_guard lock(impl_->mutex);
    impl_->stopping = true;
  }
  impl_->work_ready.notify_all();
  for (auto& requester : impl_->requesters)
    if (requester->thread.joinable()) requester->thread.join();
  for (auto& requester : impl_->requesters)
    if (requester->remote && requester->alive)
      impl_->SendTo(*requester, impl_->MakeEnvelope(EndSession{}));
}

void StatelessBackend::Start(int particle_count, const matching::MatcherOptions& matcher,
                             const grid::GridOptions& grid) {
  impl_->Start(particle_count, matcher, grid);
}

std::vector<matching::MatchResult> StatelessBackend::ProcessParticles(
    const filter::ScanStep& step, std::span<const filter::ParticleWork> work) {
  return impl_->ProcessParticles(step, work);
}

void StatelessBackend::Resample(std::span<const int> parents) { impl_->Resample(parents); }

const grid::OccupancyGrid& StatelessBackend::Map(int slot) {
  SlotMap& slot_map = impl_->maps[static_cast<std::size_t>(slot)];
  slot_map.Materialize();
  return slot_map.map.grid();
}

nlohmann::json StatelessBackend::AccountingJson() const {
  nlohmann::json json = impl_->accounting.ToJson();
  json["run_id"] = impl_->run_id;
  return json;
}

std::uint64_t StatelessBackend::run_id() const { return impl_->run_id; }

}  // namespace dgmap::transport
