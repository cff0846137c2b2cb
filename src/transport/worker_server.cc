#include "transport/worker_server.h"

#include <deque>
#include <functional>
#include <map>
#include <mutex>

#include "filter/thread_pool.h"
#include "grid/patch_pool.h"
#include "security/peer_quota.h"
#include "transport/link.h"
#include "transport/worker_session.h"

namespace dgmap::transport {
namespace {

using Clock = std::chrono::steady_clock;
using Lease = security::PeerQuota::Lease;

MapBounds Union(const std::optional<MapBounds>& a, const MapBounds& b) {
  if (!a) return b;
  const int x0 = std::min(a->origin_x, b.origin_x), y0 = std::min(a->origin_y, b.origin_y);
  const int x1 = std::max(a->origin_x + a->width, b.origin_x + b.width);
  const int y1 = std::max(a->origin_y + a->height, b.origin_y + b.height);
  return {x0, y0, x1 - x0, y1 - y0};
}

// The ROUTER takes every main robot's control messages and WorkPackages: few are in flight from
// each (a pipeline of 2, a handshake's), and a short queue per connection bounds what a flooding
// peer makes libzmq hold (TCP flow control slows it instead).
DecodeLimits RouterLimits(DecodeLimits limits) {
  limits.receive_queue = std::min(limits.receive_queue, 16);
  return limits;
}

}  // namespace

struct WorkerServer::Impl {
  struct Session {
    std::shared_ptr<WorkerSession> machine;
    Link sub, push;
    Lease lease;  // of the sessions budget
  };
  // A Stateless slot's last map here: the one it made at step `made_at` (its last WorkReply), or
  // an assembled map that was never processed (kNotMade). A cache, not state: it may be anything.
  struct LastMap {
    static constexpr std::uint64_t kNotMade = ~std::uint64_t{0};
    KeyedMap map;
    std::uint64_t made_at = kNotMade;
  };

  explicit Impl(const WorkerOptions& worker_options)
      : options(worker_options),
        session_quota(options.budgets.sessions_per_peer, options.budgets.sessions),
        queue_quota(options.budgets.queued_per_peer, options.budgets.queued),
        queue_bytes_quota(options.budgets.queued_bytes / 2, options.budgets.queued_bytes),
        runs(options.budgets.runs_per_peer, options.budgets.runs, options.session_idle),
        zap(options.security.curve()
                ? std::make_unique<security::ZapAuthenticator>(context, options.security.allowed)
                : nullptr),
        router(context, zmq::socket_type::router, "worker", RouterLimits(options.limits)),
        cache(options.cache_bytes),
        instance(FreshIdentifier()),
        // Never on the I/O thread: a long package (an authenticated peer may send 1,024 slots)
        // must not keep pings and control messages waiting.
        pool(std::max(options.threads, 1)) {
    if (zap) router.UseCurveServer(*zap, *options.security.own);
    router.Bind(options.endpoint);
    endpoint = router.LastEndpoint();
  }

  void Serve(const std::atomic<bool>& stop) {
    while (!stop) {
      std::vector<zmq::pollitem_t> items = {router.PollItem(), inbox.PollItem()};
      for (auto& [run, session] : sessions) items.push_back(session.sub.PollItem());
      Poll(items, std::chrono::milliseconds(10));
      router.Drain([this](Frame& frame) { HandleControl(frame); });
      for (auto& [run, session] : sessions)
        session.sub.Drain([&, run = run, &session = session](Frame& frame) {
          runs.Heard(run, Clock::now());
          Send(session, session.machine->OnMessage(frame.envelope, Clock::now()));
        });
      inbox.RunAll();
      std::size_t tables = 0;
      for (auto& [run, session] : sessions) {
        Send(session, session.machine->Tick(Clock::now()));
        tables += session.machine->table_bytes();
      }
      session_table_bytes = tables;
      Expire();
    }
  }

  // Everything on the ROUTER: Stateless work, pings, sessions starting and ending, and the
  // sessions' control messages (resends and Particles come this way).
  void HandleControl(Frame& frame) {
    const std::uint64_t run = frame.envelope.run_id();
    const auto kind = frame.envelope.body_case();
    // A run belongs to the key that started it; any message from that key is hearing from it.
    const bool claims =
        kind == wire::Envelope::kWorkPackage || kind == wire::Envelope::kStartPackage;
    if (!runs.Admit(run, frame.peer_key, claims, KindName(frame.envelope), Clock::now()))
      return ReplyBusy(frame, "runs");
    switch (kind) {
      case wire::Envelope::kWorkPackage:
        return QueuePackage(frame);
      case wire::Envelope::kPing:
        return ReplyPong(frame.route, run, frame.envelope.ping().nonce());
      case wire::Envelope::kStartPackage:
        if (!StartSession(run, frame.envelope.start_package(), frame.peer_address, frame.peer_key))
          return ReplyBusy(frame, "sessions");
        return ReplyPong(frame.route, run, 0);
      case wire::Envelope::kEndSession:
        if (sessions.erase(run) > 0) spdlog::info("worker: run {:016x} ended its session", run);
        runs.Forget(run);
        return Forget(run);
      default:
        break;
    }
    auto it = sessions.find(run);
    if (it == sessions.end())
      throw DecodeError("a " + std::string(KindName(frame.envelope)) + " for run " +
                        std::to_string(run) + ", which has no session here");
    try {
      Send(it->second, it->second.machine->OnMessage(frame.envelope, Clock::now()));
    } catch (const OverBudget&) {
      ReplyBusy(frame, "map");
    }
  }

  // A WorkPackage waits for a compute thread within the queue budgets; its reply goes back from
  // the I/O thread.
  void QueuePackage(Frame& frame) {
    std::optional<Lease> queued = queue_quota.Lend(frame.peer_key);
    std::optional<Lease> bytes =
        queued ? queue_bytes_quota.Lend(frame.peer_key, frame.bytes) : std::nullopt;
    if (!bytes) return ReplyBusy(frame, "queued work");
    if (!FitMaps()) return ReplyBusy(frame, "map");
    runs.Hold(frame.envelope.run_id());
    auto leases = std::make_shared<std::pair<Lease, Lease>>(std::move(*queued), std::move(*bytes));
    return PostFair(frame.peer_key, [this, leases, identity = frame.route,
                                     request = std::move(frame.envelope), received = Clock::now()] {
      // Queued past its deadline: its main robot has given up on it (and asked again).
      if (Clock::now() - received > options.package_deadline) {
        spdlog::info(
            "worker: a WorkPackage of run {:016x} waited {} ms: skipped", request.run_id(),
            std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - received).count());
        return;
      }
      auto reply = std::make_shared<wire::Envelope>(RunPackage(request));
      inbox.Post([this, identity, reply] {
        if (reply->body_case() != wire::Envelope::BODY_NOT_SET) router.Send(*reply, identity);
      });
    });
  }

  static wire::Envelope Busy(const wire::Envelope& request) {
    wire::Envelope envelope;
    envelope.set_run_id(request.run_id());
    envelope.mutable_busy()->set_request(request.sequence());
    return envelope;
  }

  // No room for it in a budget: the main robot does that work itself or elsewhere.
  void ReplyBusy(const Frame& frame, std::string_view budget) {
    LogRejected("worker " + endpoint, "Busy: no room in the " + std::string(budget) +
                                          " budget for a " + std::string(KindName(frame.envelope)) +
                                          " from key " + frame.peer_key);
    wire::Envelope busy = Busy(frame.envelope);
    router.Send(busy, frame.route);
    runs.Refused(frame.envelope.run_id());
  }

  void ReplyPong(const std::string& identity, std::uint64_t run, std::uint64_t nonce) {
    wire::Envelope envelope;
    envelope.set_run_id(run);
    wire::Pong& pong = *envelope.mutable_pong();
    pong.set_nonce(nonce);
    pong.set_instance(instance);
    pong.set_threads(static_cast<std::uint32_t>(std::max(1, pool.threads())));
    *pong.mutable_load() = ProcessLoad(0.0);
    pong.set_sessions(static_cast<std::uint32_t>(sessions.size()));
    pong.set_runs(static_cast<std::uint32_t>(runs.size()));
    if (auto it = sessions.find(run); it != sessions.end()) {
      pong.set_in_session(true);
      pong.set_member(it->second.machine->member());
      pong.set_epoch(it->second.machine->epoch());
      pong.set_next_step(it->second.machine->next_step());
    }
    router.Send(envelope, identity);
  }

  // Connects back to the address the StartPackage came from (a message names no host), as a
  // CURVE client of the key that sent it.
  bool StartSession(std::uint64_t run, const wire::StartPackage& start, const std::string& peer,
                    const std::string& peer_key) {
    const std::string& host = peer;
    if (host.empty()) throw DecodeError("a StartPackage from no peer address (not over tcp)");
    // A new StartPackage for a run replaces its session (the main robot resynchronises us).
    if (!FitMaps()) return false;
    auto old = sessions.find(run);
    std::optional<Lease> lease =
        old != sessions.end() ? std::move(old->second.lease) : session_quota.Lend(peer_key);
    if (!lease) return false;
    const std::string address =
        "tcp://" + (host.find(':') != std::string::npos ? "[" + host + "]" : host) + ":";
    Session session{std::make_shared<WorkerSession>(run, start, cache, ProcessLoad, options.limits),
                    Link(context, zmq::socket_type::sub, "worker broadcast", options.limits, run),
                    Link(context, zmq::socket_type::push, "worker push", options.limits, run),
                    std::move(*lease)};
    if (zap) {
      const security::PublicKey main_key = security::PublicKey::FromZ85(peer_key, "peer key");
      session.sub.UseCurveClient(*options.security.own, main_key);
      session.push.UseCurveClient(*options.security.own, main_key);
    }
    session.sub.Subscribe(kAllTopic);
    session.sub.Subscribe(MemberTopic(start.member()));
    session.sub.Connect(address + std::to_string(start.broadcast_port()));
    session.push.Connect(address + std::to_string(start.reply_port()));
    session.machine->LimitPatches(
        [this](std::size_t n) { return FitMaps(n * sizeof(grid::Patch)); });
    sessions.insert_or_assign(run, std::move(session));
    runs.Hold(run);
    spdlog::info(
        "worker: Stateful session for run {:016x}: member {}, epoch {}, {} particles, "
        "from step {}",
        run, start.member(), start.epoch(), start.particle_count(), start.next_step());
    return true;
  }

  void Send(Session& session, SessionOutput output) {
    for (wire::Envelope& envelope : output.push)
      if (!session.push.Send(envelope))
        spdlog::warn("worker: could not push to the main robot of run {:016x}",
                     session.machine->run());
    for (SessionTask& task : output.tasks)
      Offload(
          pool, inbox,
          [machine = session.machine, task] {
            // A task that fails ends its session (the main robot resynchronises or rescues); it
            // must not end the worker, nor leave a session processing forever.
            std::optional<matching::MatchResult> result;
            Guarded("worker task", [&] { result = machine->Compute(task); });
            return result;
          },
          [this, machine = session.machine, task](
              const std::optional<matching::MatchResult>& result, double busy) {
            auto it = sessions.find(machine->run());
            if (it == sessions.end() || it->second.machine != machine) return;  // replaced since
            if (result)
              return Send(it->second, machine->OnResult(task, *result, busy, Clock::now()));
            spdlog::warn("worker: a task of run {:016x} failed: session dropped", machine->run());
            cache.Drop(machine->run());
            sessions.erase(it);
          });
  }

  // --- Stateless -------------------------------------------------------------------------------

  // WorkPackages wait per peer key and the threads take the peers' in turn: a peer that floods
  // delays another's package by the packages in progress, not by all it has queued. (With a
  // short --session-idle-s a hostile key's runs are replaced often, so it queues much.)
  void PostFair(const std::string& key, std::function<void()> job) {
    {
      std::lock_guard lock(fair_mutex);
      fair_waiting[key].push_back(std::move(job));
    }
    pool.Post([this] {
      std::function<void()> next;
      {
        std::lock_guard lock(fair_mutex);
        auto it = fair_waiting.upper_bound(fair_last);  // one job waits per Post: never empty
        if (it == fair_waiting.end()) it = fair_waiting.begin();
        next = std::move(it->second.front());
        it->second.pop_front();
        fair_last = it->first;
        if (it->second.empty()) fair_waiting.erase(it);
      }
      next();
    });
  }

  // Matches a WorkPackage's particles (on a compute thread), or answers MissingPatches naming
  // the patches, and the slots whose base map, it does not have. No reply to a bad package.
  wire::Envelope RunPackage(const wire::Envelope& request) {
    wire::Envelope reply;
    Guarded("worker " + endpoint, [&] {
      try {
        reply = Match(request.run_id(), request);
      } catch (const OverBudget&) {
        reply = Busy(request);
      }
    });
    reply.set_run_id(request.run_id());
    return reply;
  }

  std::vector<KeyedMap> Assemble(std::uint64_t run, const wire::WorkPackage& package,
                                 wire::MissingPatches& missing) {
    const PatchBundle bundle = DecompressBundle(package.patches(), options.limits);
    if (!FitMaps(bundle.contents.size() * sizeof(grid::Patch)))
      throw OverBudget("work_package: no room for its patches");
    const int n = package.slot_size();
    if (bundle.maps.size() != static_cast<std::size_t>(n))
      throw DecodeError("work_package.patches: " + std::to_string(bundle.maps.size()) +
                        " patch tables for " + std::to_string(n) + " particles");
    const ContentIndex contents = IndexContents(bundle.contents);
    const grid::GridOptions grid = FromProto(package.grid());
    std::vector<PatchKey> lacking;
    std::vector<KeyedMap> maps;
    for (int i = 0; i < n; ++i) {
      // The slot's last map here, taken out: usually the same lineage one scan earlier, so only
      // the patches that changed since are looked up (a copy would hold every patch twice).
      std::optional<LastMap> last = TakeLastMap(run, package.slot(i));
      const std::uint64_t base = package.base().empty() ? 0 : package.base(i);
      const std::vector<PatchKey>& table = bundle.maps[static_cast<std::size_t>(i)];
      if (base != 0 && !table.empty())
        throw DecodeError("work_package: slot " + std::to_string(package.slot(i)) +
                          " has both a base map and a patch table");
      if (base == 0) {
        maps.push_back(AssembleMap(grid, table, contents, cache, run, lacking,
                                   last ? std::optional(std::move(last->map)) : std::nullopt));
      } else if (last && last->made_at == base - 1) {  // "the map you made at step base - 1"
        maps.push_back(std::move(last->map));
      } else {
        missing.add_need_table(package.slot(i));
        maps.emplace_back(grid);
      }
    }
    *missing.mutable_patches() = ToProto(lacking);
    return maps;
  }

  wire::Envelope Match(std::uint64_t run, const wire::Envelope& request) {
    const auto start = Clock::now();
    const wire::WorkPackage& package = request.work_package();
    wire::Envelope reply;
    wire::MissingPatches& missing = *reply.mutable_missing_patches();
    std::vector<KeyedMap> maps = Assemble(run, package, missing);
    if (missing.patches().px_size() > 0 || missing.need_table_size() > 0) {
      missing.set_request(request.sequence());
      // What was assembled is the start of the retry (not a base: it is no result).
      for (int i = 0; i < package.slot_size(); ++i)
        PutLastMap(run, package.slot(i), {std::move(maps[static_cast<std::size_t>(i)])});
      return reply;
    }
    const geometry::LaserScan scan = FromProto(package.scan());
    const matching::MatcherOptions matcher = FromProto(package.matcher());
    const matching::PreparedScan prepared = matching::PrepareScan(scan, matcher);
    const filter::ScanStep step{package.step(), &scan, &prepared, package.match()};
    const std::vector<filter::ParticleWork> work = WorkOf(package.predicted(), package.noise());
    wire::WorkReply& work_reply = *reply.mutable_work_reply();
    work_reply.set_step(package.step());
    work_reply.set_request(request.sequence());
    PatchBundle changed;
    std::optional<MapBounds> bounds;
    for (int i = 0; i < package.slot_size(); ++i) {
      // Matching copies the shared patches the scan writes: a slot's worth past the budget at most.
      if (!FitMaps()) throw OverBudget("work_package: no room for its maps");
      KeyedMap& map = maps[static_cast<std::size_t>(i)];
      const MapBounds before = BoundsOf(map.grid());
      AddResult(
          work_reply, package.slot(i),
          filter::ProcessParticle(map.grid(), step, work[static_cast<std::size_t>(i)], matcher));
      for (KeyedMap::Change& change : map.NameChanges(package.step(), package.slot(i))) {
        changed.contents.push_back(DiffPatch(change.base.get(), *change.patch, change.key, true));
        cache.Insert(run, change.key, std::move(change.patch), /*keep=*/false);  // the map holds it
      }
      // The union of the grown tables: a hint for the main robot to grow its tables once.
      if (BoundsOf(map.grid()) != before) bounds = Union(bounds, BoundsOf(map.grid()));
    }
    if (!changed.contents.empty()) work_reply.set_changed_patches(CompressBundle(changed));
    if (bounds) *work_reply.mutable_bounds() = ToProto(*bounds);
    *work_reply.mutable_load() = ProcessLoad(Seconds(Clock::now() - start));
    for (int i = 0; i < package.slot_size(); ++i)
      PutLastMap(run, package.slot(i),
                 {std::move(maps[static_cast<std::size_t>(i)]), package.step()});
    return reply;
  }

  std::optional<LastMap> TakeLastMap(std::uint64_t run, std::uint32_t slot) {
    std::lock_guard lock(last_maps_mutex);
    auto node = last_maps.extract({run, slot});
    if (node.empty()) return std::nullopt;
    return std::move(node.mapped());
  }

  void PutLastMap(std::uint64_t run, std::uint32_t slot, LastMap map) {
    std::lock_guard lock(last_maps_mutex);
    last_maps.insert_or_assign({run, slot}, std::move(map));
  }

  // --- the map budget --------------------------------------------------------------------------

  std::size_t MapBytes() {
    std::size_t bytes = static_cast<std::size_t>(std::max<std::int64_t>(grid::LivePatches(), 0)) *
                            sizeof(grid::Patch) +
                        session_table_bytes;
    std::lock_guard lock(last_maps_mutex);
    for (const auto& [key, last] : last_maps) bytes += last.map.table_bytes();
    return bytes;
  }

  // Within the map budget with `extra` bytes more, after dropping Stateless last maps (a cache)
  // if needed, the run with the most first; false if there is no room all the same, and at once
  // for more than half the budget (nobody's cache is dropped for a message that big).
  bool FitMaps(std::size_t extra = 0) {
    if (extra > options.budgets.map_bytes / 2) return false;
    while (MapBytes() + extra > options.budgets.map_bytes) {
      std::lock_guard lock(last_maps_mutex);
      std::map<std::uint64_t, std::size_t> bytes;  // per run
      for (const auto& [key, last] : last_maps) bytes[key.first] += last.map.table_bytes() + 1;
      if (bytes.empty()) return false;
      const std::uint64_t run = std::max_element(bytes.begin(), bytes.end(), [](auto& a, auto& b) {
                                  return a.second < b.second;
                                })->first;
      DropLastMapsLocked(run);
    }
    return true;
  }

  void DropLastMapsLocked(std::uint64_t run) {
    std::erase_if(last_maps, [&](const auto& entry) { return entry.first.first == run; });
  }

  // --- forgetting ------------------------------------------------------------------------------

  void Forget(std::uint64_t run) {
    cache.Drop(run);
    std::lock_guard lock(last_maps_mutex);
    DropLastMapsLocked(run);
  }

  // A run whose main robot has been silent for the idle limit (it pings while it sends nothing
  // else): its session, cache and maps go, also while its tasks run.
  void Expire() {
    for (std::uint64_t run : runs.Expire(Clock::now())) {
      spdlog::info("worker: run {:016x} silent for {} s: dropped", run,
                   std::chrono::duration_cast<std::chrono::seconds>(options.session_idle).count());
      sessions.erase(run);
      Forget(run);
    }
  }

  WorkerOptions options;
  // The budgets (before what holds their leases, so destroyed after it).
  security::PeerQuota session_quota, queue_quota, queue_bytes_quota;
  WorkerRuns runs;
  zmq::context_t context;
  // CURVE: the ZAP handler, before every CURVE socket and destroyed after them (member order).
  std::unique_ptr<security::ZapAuthenticator> zap;
  Link router;
  std::string endpoint;
  PatchCache cache;
  std::uint64_t instance;
  std::map<std::uint64_t, Session> sessions;
  std::atomic<std::size_t> session_table_bytes{0};
  Inbox inbox;

  std::mutex last_maps_mutex;
  std::map<std::pair<std::uint64_t, std::uint32_t>, LastMap> last_maps;  // (run, slot)
  std::mutex fair_mutex;
  std::map<std::string, std::deque<std::function<void()>>> fair_waiting;  // per peer key
  std::string fair_last;                                                  // the key served last
  filter::ThreadPool pool;  // last: its threads end before what their tasks use
};

WorkerServer::WorkerServer(const WorkerOptions& options) : impl_(std::make_unique<Impl>(options)) {}
WorkerServer::~WorkerServer() = default;
const std::string& WorkerServer::endpoint() const { return impl_->endpoint; }
void WorkerServer::Serve(const std::atomic<bool>& stop) { impl_->Serve(stop); }

}  // namespace dgmap::transport
