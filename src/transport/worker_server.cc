#include "transport/worker_server.h"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <unordered_set>
#include <variant>

#include "filter/matching_backend.h"
#include "transport/keyed_map.h"
#include "transport/patch_cache.h"
#include "transport/sockets.h"

namespace dgmap::transport {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

WorkerLoad ProcessLoad(double busy_seconds) {
  return {busy_seconds, ProcessCpuSeconds(), ProcessWallSeconds()};
}

std::string Topic(std::uint32_t member) { return "m" + std::to_string(member) + "."; }

using ContentIndex = std::unordered_map<PatchKey, const PatchContent*, PatchKeyHash>;

ContentIndex IndexContents(const std::vector<PatchContent>& contents) {
  ContentIndex index;
  index.reserve(contents.size());
  for (const PatchContent& content : contents) index.emplace(content.key, &content);
  return index;
}

// Builds a map from its patch table: patches sent along first, then the cache. Patches that are
// neither are reported in `missing` (and the map is then incomplete). `start`, when given, is a
// map that probably shares most of the table (this slot's last map here): only the positions
// whose names differ are looked up.
KeyedMap AssembleMap(const grid::GridOptions& options, const std::vector<PatchKey>& table,
                     const ContentIndex& contents, PatchCache& cache, std::uint64_t run,
                     std::vector<PatchKey>& missing, std::optional<KeyedMap> start = std::nullopt) {
  KeyedMap map = start ? std::move(*start) : KeyedMap(options);
  for (const PatchKey& key : table) {
    if (start) {
      const PatchKey* have = map.KeyAt(key.px, key.py);
      if (have && *have == key) continue;
    }
    std::shared_ptr<const grid::Patch> patch;
    if (auto sent = contents.find(key); sent != contents.end()) {
      patch = ApplyContent(nullptr, *sent->second);
      cache.Insert(run, key, patch);
    } else {
      patch = cache.Find(run, key);
    }
    if (!patch) {
      missing.push_back(key);
      continue;
    }
    map.Adopt(key, std::move(patch));
  }
  if (start && missing.empty() && map.patch_count() > table.size()) {
    // Positions the start map has and the table does not.
    auto position = [](const PatchKey& key) {
      return (static_cast<std::int64_t>(key.py) << 32) ^ static_cast<std::uint32_t>(key.px);
    };
    std::unordered_set<std::int64_t> wanted;
    for (const PatchKey& key : table) wanted.insert(position(key));
    std::vector<std::pair<int, int>> extra;
    map.ForEachPatch([&](const PatchKey& key, const auto&) {
      if (!wanted.contains(position(key))) extra.emplace_back(key.px, key.py);
    });
    for (const auto& [px, py] : extra) map.Remove(px, py);
  }
  return map;
}

// One Stateful session: the particles a main robot's run gave this worker.
struct Session {
  enum class Phase { kAwaitSync, kAwaitParticles, kAwaitSensor, kProcessing };

  std::uint64_t run = 0;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::uint32_t particle_count = 0;
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  zmq::socket_t sub;
  zmq::socket_t push;
  std::uint64_t sequence = 0;
  Clock::time_point last_heard = Clock::now();

  // Protocol state: the worker alternates sync(s) → [Particles] → SensorData(s) → sync(s + 1).
  Phase phase = Phase::kAwaitSync;
  std::uint64_t step = 0;
  std::unordered_map<std::uint32_t, KeyedMap> maps;  // the slots held
  // Maps of an unfinished Particles transfer (they keep its patches findable, see ApplyParticles).
  std::unordered_map<std::uint32_t, KeyedMap> partial;
  std::vector<std::uint32_t> awaiting;  // slots the last IndexMessage left missing
  std::optional<ResampleMessage> last_resample;
  std::optional<std::uint64_t> last_ack_transfer;
  std::map<std::uint64_t, Envelope> early;  // sync and sensor messages for later steps
  Clock::time_point last_recover_request;

  // The step being processed, and the finished one (for a resend).
  geometry::LaserScan scan;
  std::shared_ptr<const matching::PreparedScan> prepared;
  bool match = true;
  std::size_t outstanding = 0;
  std::vector<ParticleResult> unsent;
  std::vector<PoseStep> unsent_steps;
  double unsent_busy = 0.0;
  Clock::time_point first_unsent;
  std::vector<ParticleResult> finished;
  std::vector<PoseStep> finished_steps;
  std::optional<std::uint64_t> finished_step;
};

struct StatelessTask {
  std::string identity;
  std::uint64_t run = 0;
  std::uint64_t request = 0;
  WorkPackage package;
};

struct StatefulTask {
  std::shared_ptr<Session> session;
  std::uint64_t step = 0;
  std::uint32_t slot = 0;
  filter::ParticleWork work;
};

using Task = std::variant<StatelessTask, StatefulTask>;

struct StatelessOutput {
  std::string identity;
  std::string bytes;
};

struct StatefulOutput {
  std::shared_ptr<Session> session;
  std::uint64_t step = 0;
  ParticleResult result;
  PoseStep pose_step{};  // the result's pose from the predicted one
  double busy_seconds = 0.0;
};

using Output = std::variant<StatelessOutput, StatefulOutput>;

}  // namespace

struct WorkerServer::Impl {
  explicit Impl(const WorkerOptions& worker_options)
      : options(worker_options), cache(worker_options.cache_bytes), instance(FreshIdentifier()) {
    router = OpenSocket(context, zmq::socket_type::router, options.limits);
    router.bind(options.endpoint);
    endpoint = router.get(zmq::sockopt::last_endpoint);
    wake = OpenSocket(context, zmq::socket_type::pull, options.limits);
    wake.bind("inproc://wake");
    // One thread: match on the I/O thread itself, between polls (no hand-over, no wake-ups).
    if (options.threads > 1)
      for (int i = 0; i < options.threads; ++i) compute.emplace_back([this] { ComputeLoop(); });
  }

  ~Impl() {
    {
      std::lock_guard lock(task_mutex);
      stopping = true;
    }
    task_ready.notify_all();
    for (std::thread& thread : compute) thread.join();
  }

  // --- compute threads -------------------------------------------------------------------------

  void ComputeLoop() {
    zmq::socket_t signal = OpenSocket(context, zmq::socket_type::push, options.limits);
    signal.connect("inproc://wake");
    for (;;) {
      Task task;
      {
        std::unique_lock lock(task_mutex);
        task_ready.wait(lock, [this] { return stopping || !tasks.empty(); });
        if (stopping) return;
        task = std::move(tasks.front());
        tasks.pop_front();
      }
      std::optional<Output> executed = Execute(task);
      if (!executed) continue;
      Output output = std::move(*executed);
      bool wake_io = false;
      {
        std::lock_guard lock(outbox_mutex);
        wake_io = outbox.empty();  // otherwise the I/O thread has been woken and will drain it all
        outbox.push_back(std::move(output));
      }
      if (wake_io) SendFrame(signal, "");
    }
  }

  Output Run(StatelessTask& task) {
    const auto start = Clock::now();
    WorkPackage& package = task.package;
    std::vector<PatchKey> missing;
    std::vector<std::uint32_t> need_table;
    const ContentIndex contents = IndexContents(package.patches.contents);
    std::vector<KeyedMap> maps;
    maps.reserve(package.slots.size());
    for (std::size_t i = 0; i < package.slots.size(); ++i) {
      // The slot's last map here, if any: usually the same lineage one scan earlier, so that only
      // the patches that changed since are looked up (a cache, not state: it may be anything).
      // Taken out, not copied: a copy would hold every patch twice and force a copy of each one
      // written.
      std::optional<LastMap> last;
      {
        std::lock_guard lock(last_maps_mutex);
        if (auto it = last_maps.find({task.run, package.slots[i]}); it != last_maps.end()) {
          last = std::move(it->second);
          last_maps.erase(it);
        }
      }
      const std::uint64_t base = package.bases.empty() ? 0 : package.bases[i];
      if (base != 0) {
        // "The map you made for this slot at step base - 1": used as it is, if it is that one.
        if (last && last->made_at == base - 1) {
          maps.push_back(std::move(last->map));
        } else {
          need_table.push_back(package.slots[i]);
          maps.emplace_back(package.grid);
        }
        continue;
      }
      maps.push_back(
          AssembleMap(package.grid, package.patches.maps[i], contents, cache, task.run, missing,
                      last ? std::optional<KeyedMap>(std::move(last->map)) : std::nullopt));
    }
    Envelope reply;
    reply.run_id = task.run;
    reply.sequence = ++stateless_sequence;
    if (!missing.empty() || !need_table.empty()) {
      // Keep what was assembled as the start of the retry (not as a base: it is not a result).
      {
        std::lock_guard lock(last_maps_mutex);
        for (std::size_t i = 0; i < package.slots.size(); ++i)
          last_maps.insert_or_assign({task.run, package.slots[i]}, LastMap{std::move(maps[i])});
      }
      reply.body = MissingPatches{task.request, 0, 0, std::move(missing), std::move(need_table)};
      return StatelessOutput{task.identity, Encode(reply)};
    }
    const matching::PreparedScan prepared = matching::PrepareScan(package.scan, package.matcher);
    const filter::ScanStep step{package.step, &package.scan, &prepared, package.match};
    WorkReply work_reply;
    work_reply.step = package.step;
    work_reply.request = task.request;
    for (std::size_t i = 0; i < package.slots.size(); ++i) {
      KeyedMap& map = maps[i];
      const std::uint32_t slot = package.slots[i];
      const MapBounds before = BoundsOf(map.grid());
      work_reply.results.push_back(
          {slot, filter::ProcessParticle(map.grid(), step, package.work[i], package.matcher)});
      for (KeyedMap::Change& change : map.NameChanges(package.step, slot)) {
        work_reply.changed.push_back(
            DiffPatch(change.base.get(), *change.patch, change.key, /*relative=*/true));
        cache.Insert(task.run, change.key, std::move(change.patch),
                     /*keep=*/false);  // the memo holds it
      }
      // The union of the grown tables: a hint for the main robot to grow its tables once.
      if (BoundsOf(map.grid()) != before)
        work_reply.bounds = Union(work_reply.bounds, BoundsOf(map.grid()));
    }
    work_reply.load = ProcessLoad(SecondsSince(start));
    {
      std::lock_guard lock(last_maps_mutex);
      for (std::size_t i = 0; i < package.slots.size(); ++i)
        last_maps.insert_or_assign({task.run, package.slots[i]},
                                   LastMap{std::move(maps[i]), package.step});
    }
    reply.body = std::move(work_reply);
    return StatelessOutput{task.identity, Encode(reply)};
  }

  static MapBounds Union(const std::optional<MapBounds>& a, const MapBounds& b) {
    if (!a) return b;
    const int x0 = std::min(a->origin_x, b.origin_x), y0 = std::min(a->origin_y, b.origin_y);
    const int x1 = std::max(a->origin_x + a->width, b.origin_x + b.width);
    const int y1 = std::max(a->origin_y + a->height, b.origin_y + b.height);
    return {x0, y0, x1 - x0, y1 - y0};
  }

  Output Run(StatefulTask& task) {
    const auto start = Clock::now();
    Session& session = *task.session;
    KeyedMap& map = session.maps.at(task.slot);
    const filter::ScanStep step{task.step, &session.scan, session.prepared.get(), session.match};
    StatefulOutput output;
    output.session = task.session;
    output.step = task.step;
    output.result = {task.slot,
                     filter::ProcessParticle(map.grid(), step, task.work, session.matcher)};
    output.pose_step = StepBetween(task.work.predicted, output.result.result.pose);
    // No naming here: the patches this scan changed are named at the next IndexMessage (see
    // NameHeldMaps), so between two of them each patch is copied once, not once per scan.
    output.busy_seconds = SecondsSince(start);
    return output;
  }

  std::optional<Output> Execute(Task& task) {
    try {
      return std::visit([this](auto& t) { return Run(t); }, task);
    } catch (const std::exception& error) {
      // A message that passed the decoder but still cannot be processed: drop it, keep serving.
      spdlog::error("worker: could not process a task: {}", error.what());
      return std::nullopt;
    }
  }

  void Post(Task task) {
    if (compute.empty()) {
      inline_tasks.push_back(std::move(task));
      return;
    }
    {
      std::lock_guard lock(task_mutex);
      tasks.push_back(std::move(task));
    }
    task_ready.notify_one();
  }

  // Inline mode: one task, then back to the sockets.
  void RunInlineTask() {
    if (inline_tasks.empty()) return;
    Task task = std::move(inline_tasks.front());
    inline_tasks.pop_front();
    if (std::optional<Output> output = Execute(task)) {
      std::lock_guard lock(outbox_mutex);
      outbox.push_back(std::move(*output));
    }
  }

  // --- the I/O thread --------------------------------------------------------------------------

  void Serve(const std::atomic<bool>& stop) {
    while (!stop) {
      std::vector<zmq::pollitem_t> items = {{router.handle(), 0, ZMQ_POLLIN, 0},
                                            {wake.handle(), 0, ZMQ_POLLIN, 0}};
      std::vector<std::shared_ptr<Session>> polled;
      for (auto& [run, session] : sessions) {
        items.push_back({session->sub.handle(), 0, ZMQ_POLLIN, 0});
        polled.push_back(session);
      }
      Poll(items.data(), items.size(),
           std::chrono::milliseconds(!inline_tasks.empty() ? 0
                                     : HasUnsent()         ? 10
                                                           : 20));
      if (items[0].revents & ZMQ_POLLIN) DrainRouter();
      if (items[1].revents & ZMQ_POLLIN) {
        while (ReceiveNow(wake)) {
        }
      }
      for (std::size_t i = 0; i < polled.size(); ++i)
        if (items[i + 2].revents & ZMQ_POLLIN) DrainSubscription(polled[i]);
      RunInlineTask();
      DrainOutbox();
      FlushAged();
      ExpireSessions();
    }
  }

  bool HasUnsent() const {
    for (const auto& [run, session] : sessions)
      if (!session->unsent.empty()) return true;
    return false;
  }

  void DrainRouter() {
    for (int received = 0; received < 256; ++received) {
      std::optional<std::vector<zmq::message_t>> received_parts = ReceiveNow(router);
      if (!received_parts) return;
      std::vector<zmq::message_t>& parts = *received_parts;
      if (parts.size() != 2) {
        LogRejected("worker " + endpoint,
                    "a message of " + std::to_string(parts.size()) + " parts (expected 2)");
        continue;
      }
      std::optional<Envelope> envelope = Decode(parts[1].data(), parts[1].size(), options.limits,
                                                std::nullopt, "worker " + endpoint);
      if (!envelope) continue;
      std::string identity = parts[0].to_string();
      std::string peer;  // the main robot's address as seen from here (tcp only)
      try {
        peer = parts[1].gets("Peer-Address");
      } catch (const zmq::error_t&) {
      }
      HandleControl(identity, std::move(*envelope), peer);
    }
  }

  void Reply(const std::string& identity, const Envelope& envelope) {
    const std::string bytes = Encode(envelope);
    if (!SendFrame(router, identity, true) || !SendFrame(router, bytes)) {
      spdlog::debug("worker: reply to a peer that is gone dropped");
    }
  }

  Pong MakePong(std::uint64_t nonce, std::uint64_t run) {
    Pong pong;
    pong.nonce = nonce;
    pong.instance = instance;
    pong.threads = static_cast<std::uint32_t>(std::max<std::size_t>(1, compute.size()));
    pong.load = ProcessLoad(0.0);
    if (auto it = sessions.find(run); it != sessions.end()) {
      pong.in_session = true;
      pong.member = it->second->member;
      pong.epoch = it->second->epoch;
      pong.next_step = it->second->step;
    }
    return pong;
  }

  void HandleControl(const std::string& identity, Envelope envelope, const std::string& peer) {
    if (auto* package = std::get_if<WorkPackage>(&envelope.body)) {
      stateless_runs[envelope.run_id] = Clock::now();
      Post(StatelessTask{identity, envelope.run_id, envelope.sequence, std::move(*package)});
      return;
    }
    if (auto* ping = std::get_if<Ping>(&envelope.body)) {
      Reply(identity, {kProtocolVersion, envelope.run_id, ++control_sequence,
                       MakePong(ping->nonce, envelope.run_id)});
      return;
    }
    if (auto* start = std::get_if<StartPackage>(&envelope.body)) {
      StartSession(envelope.run_id, *start, peer);
      Reply(identity,
            {kProtocolVersion, envelope.run_id, ++control_sequence, MakePong(0, envelope.run_id)});
      return;
    }
    if (std::holds_alternative<EndSession>(envelope.body)) {
      if (sessions.erase(envelope.run_id) > 0)
        spdlog::info("worker: run {:016x} ended its session", envelope.run_id);
      cache.Drop(envelope.run_id);
      DropLastMaps(envelope.run_id);
      return;
    }
    // Everything else belongs to a session (resends and Particles come this way).
    auto it = sessions.find(envelope.run_id);
    if (it == sessions.end()) {
      LogRejected("worker " + endpoint, std::string("a ") + BodyName(envelope.body) + " for run " +
                                            std::to_string(envelope.run_id) +
                                            ", which has no session here");
      return;
    }
    HandleSession(it->second, std::move(envelope));
  }

  void StartSession(std::uint64_t run, const StartPackage& start, const std::string& peer) {
    auto session = std::make_shared<Session>();
    session->run = run;
    session->member = start.member;
    session->epoch = start.epoch;
    session->particle_count = start.particle_count;
    session->matcher = start.matcher;
    session->grid = start.grid;
    session->step = start.next_step;
    session->phase = Session::Phase::kAwaitSync;
    const std::string host = start.main_host.empty() ? peer : start.main_host;
    if (host.empty()) {
      LogRejected("worker " + endpoint,
                  "a StartPackage without a host, over a transport without peer addresses");
      return;
    }
    const std::string bracketed = host.find(':') != std::string::npos ? "[" + host + "]" : host;
    session->sub = OpenSocket(context, zmq::socket_type::sub, options.limits);
    session->sub.set(zmq::sockopt::subscribe, "all");
    session->sub.set(zmq::sockopt::subscribe, Topic(start.member));
    session->sub.connect("tcp://" + bracketed + ":" + std::to_string(start.broadcast_port));
    session->push = OpenSocket(context, zmq::socket_type::push, options.limits);
    session->push.connect("tcp://" + bracketed + ":" + std::to_string(start.reply_port));
    // A new StartPackage for a run replaces its session (the main robot resynchronises us).
    sessions[run] = session;
    spdlog::info(
        "worker: Stateful session for run {:016x}: member {}, epoch {}, {} particles, from step {}",
        run, start.member, start.epoch, start.particle_count, start.next_step);
  }

  void DrainSubscription(const std::shared_ptr<Session>& session) {
    for (int received = 0; received < 256; ++received) {
      std::optional<std::vector<zmq::message_t>> received_parts = ReceiveNow(session->sub);
      if (!received_parts) return;
      std::vector<zmq::message_t>& parts = *received_parts;
      if (parts.size() != 2) {
        LogRejected("worker broadcast",
                    "a message of " + std::to_string(parts.size()) + " parts (expected 2)");
        continue;
      }
      std::optional<Envelope> envelope = Decode(parts[1].data(), parts[1].size(), options.limits,
                                                session->run, "worker broadcast");
      if (!envelope) continue;
      HandleSession(session, std::move(*envelope));
      if (auto it = sessions.find(session->run); it == sessions.end() || it->second != session)
        return;
    }
  }

  void Push(Session& session, Body body) {
    const std::string bytes =
        Encode({kProtocolVersion, session.run, ++session.sequence, std::move(body)});
    if (!SendFrame(session.push, bytes))
      spdlog::warn("worker: could not push to the main robot of run {:016x}", session.run);
  }

  void RequestRecovery(Session& session, std::uint64_t step) {
    if (Clock::now() - session.last_recover_request < std::chrono::milliseconds(50)) return;
    session.last_recover_request = Clock::now();
    Push(session, Recover{session.member, session.epoch, step});
  }

  static std::optional<std::uint64_t> SyncStep(const Body& body) {
    if (auto* go_on = std::get_if<GoOn>(&body)) return go_on->next_step;
    if (auto* index = std::get_if<IndexMessage>(&body)) return index->next_step;
    return std::nullopt;
  }

  void HandleSession(const std::shared_ptr<Session>& pointer, Envelope envelope) {
    Session& session = *pointer;
    session.last_heard = Clock::now();
    using Phase = Session::Phase;
    if (auto* particles = std::get_if<Particles>(&envelope.body)) {
      if (session.phase == Phase::kAwaitParticles && particles->next_step == session.step) {
        ApplyParticles(session, *particles);
        Advance(pointer);  // a SensorData may have arrived (resent) while the maps were missing
      } else if (session.last_ack_transfer == particles->transfer) {
        Push(session,
             ParticlesAck{particles->transfer, session.member, session.epoch});  // our ack was lost
      }
      return;
    }
    if (auto* sensor = std::get_if<SensorData>(&envelope.body)) {
      if (session.finished_step == sensor->step) {
        ResendFinished(session);  // the main robot missed replies
        return;
      }
      if (session.phase == Phase::kProcessing && sensor->step == session.step) return;  // duplicate
      if (session.phase == Phase::kAwaitSensor && sensor->step == session.step) {
        StartStep(pointer, std::move(*sensor));
        return;
      }
      if (sensor->step >= session.step) {
        // A later step than we can do: we missed a sync message (or the Particles).
        const std::uint64_t step = sensor->step;
        session.early.insert_or_assign(step * 2 + 1, std::move(envelope));
        RequestRecovery(session, session.step);
      }
      return;
    }
    if (std::optional<std::uint64_t> next_step = SyncStep(envelope.body)) {
      if (session.phase == Phase::kAwaitSync && *next_step == session.step) {
        ApplySync(pointer, envelope.body);
        return;
      }
      const bool repeat = *next_step == session.step && session.phase != Phase::kAwaitSync;
      if (repeat && session.last_resample && session.last_resample->next_step == *next_step &&
          std::holds_alternative<IndexMessage>(envelope.body)) {
        Push(session, *session.last_resample);  // our ResampleMessage was lost
        return;
      }
      if (*next_step > session.step) {
        session.early.insert_or_assign(*next_step * 2, std::move(envelope));
        // sync(s + 1) while we are still at s is normal only when we are processing s.
        if (!(session.phase == Phase::kProcessing && *next_step == session.step + 1))
          RequestRecovery(session, session.step);
      }
      return;
    }
    LogRejected("worker session", std::string("unexpected ") + BodyName(envelope.body));
  }

  // Applies the next buffered message if it is the one the protocol waits for.
  void Advance(const std::shared_ptr<Session>& session) {
    while (!session->early.empty()) {
      auto it = session->early.begin();
      // Keys: 2s for sync(s), 2s + 1 for SensorData(s); anything older than the state is stale.
      const std::uint64_t wanted = session->phase == Session::Phase::kAwaitSync ? 2 * session->step
                                   : session->phase == Session::Phase::kAwaitSensor
                                       ? 2 * session->step + 1
                                       : UINT64_MAX;
      while (it != session->early.end() && it->first < wanted && wanted != UINT64_MAX)
        it = session->early.erase(it);
      if (it == session->early.end() || it->first != wanted) return;
      Envelope envelope = std::move(it->second);
      session->early.erase(it);
      HandleSession(session, std::move(envelope));
    }
  }

  // Names the patches the held maps changed since the last IndexMessage (s, slot, px, py), s the
  // last step processed: the name of a patch's content after step s, which the main robot gives
  // the same patches when it brings its container up to that step (StatefulBackend's Flush).
  // Only the handshake that follows needs names: the main robot refers to them in Particles.
  // Naming freezes the named patches (the names hold them), so that a scan writing one copies it;
  // naming once per handshake instead of once per scan copies each patch once per interval.
  void NameHeldMaps(Session& session) {
    if (!session.finished_step) return;
    for (auto& [slot, map] : session.maps)
      for (KeyedMap::Change& change : map.NameChanges(*session.finished_step, slot))
        cache.Insert(session.run, change.key, std::move(change.patch), /*keep=*/false);
  }

  void ApplySync(const std::shared_ptr<Session>& pointer, const Body& body) {
    Session& session = *pointer;
    if (auto* index = std::get_if<IndexMessage>(&body)) {
      if (index->owners.size() != session.particle_count) {
        LogRejected("worker session", "an IndexMessage with " +
                                          std::to_string(index->owners.size()) + " owners for " +
                                          std::to_string(session.particle_count) + " particles");
        return;
      }
      NameHeldMaps(session);
      std::unordered_map<std::uint32_t, KeyedMap> held;
      ResampleMessage resample{index->next_step, session.member, session.epoch, {}};
      for (std::uint32_t slot = 0; slot < session.particle_count; ++slot) {
        if (index->owners[slot] != static_cast<std::int32_t>(session.member)) continue;
        const std::uint32_t parent = index->parents.empty() ? slot : index->parents[slot];
        if (auto it = session.maps.find(parent); it != session.maps.end()) {
          held.emplace(slot, it->second);  // a copy: patches are shared copy-on-write
        } else {
          resample.missing.push_back(slot);
        }
      }
      session.maps = std::move(held);
      session.awaiting = resample.missing;
      session.partial.clear();
      session.phase =
          resample.missing.empty() ? Session::Phase::kAwaitSensor : Session::Phase::kAwaitParticles;
      session.last_resample = resample;
      Push(session, std::move(resample));
    } else {
      session.phase = Session::Phase::kAwaitSensor;
    }
    Advance(pointer);
  }

  void ApplyParticles(Session& session, const Particles& particles) {
    const ContentIndex contents = IndexContents(particles.patches.contents);
    std::vector<PatchKey> missing;
    std::unordered_map<std::uint32_t, KeyedMap> built;
    for (std::size_t i = 0; i < particles.slots.size(); ++i) {
      const std::uint32_t slot = particles.slots[i];
      if (std::find(session.awaiting.begin(), session.awaiting.end(), slot) ==
          session.awaiting.end())
        continue;
      built.emplace(slot, AssembleMap(session.grid, particles.patches.maps[i], contents, cache,
                                      session.run, missing));
    }
    if (!missing.empty()) {
      // The maps built so far stay here until the transfer completes: they hold the patches
      // found, which the cache alone might evict while we wait for the rest (a livelock when one
      // transfer is larger than the cache).
      for (auto& [slot, map] : built) session.partial.insert_or_assign(slot, std::move(map));
      Push(session, MissingPatches{
                        particles.transfer, session.member, session.epoch, std::move(missing), {}});
      return;
    }
    session.partial.clear();
    for (auto& [slot, map] : built) {
      session.maps.insert_or_assign(slot, std::move(map));
      session.awaiting.erase(std::find(session.awaiting.begin(), session.awaiting.end(), slot));
    }
    session.last_ack_transfer = particles.transfer;
    Push(session, ParticlesAck{particles.transfer, session.member, session.epoch});
    if (session.awaiting.empty()) session.phase = Session::Phase::kAwaitSensor;
  }

  void StartStep(const std::shared_ptr<Session>& pointer, SensorData sensor) {
    Session& session = *pointer;
    for (std::uint32_t slot : sensor.slots) {
      if (!session.maps.contains(slot)) {
        // Out of step with the main robot: answer nothing, so that it times us out and
        // resynchronises this worker.
        LogRejected("worker session", "SensorData for slot " + std::to_string(slot) +
                                          ", which this worker does not hold");
        return;
      }
    }
    session.scan = std::move(sensor.scan);
    session.match = sensor.match;
    session.prepared = std::make_shared<const matching::PreparedScan>(
        matching::PrepareScan(session.scan, session.matcher));
    session.outstanding = sensor.slots.size();
    session.finished.clear();
    session.finished_steps.clear();
    session.finished_step.reset();
    session.phase = Session::Phase::kProcessing;
    for (std::size_t i = 0; i < sensor.slots.size(); ++i)
      Post(StatefulTask{pointer, sensor.step, sensor.slots[i], sensor.work[i]});
    if (sensor.slots.empty()) FinishStep(pointer);
  }

  // The last batch of a step also carries the process clocks (for the CPU load figures).
  void FlushResults(Session& session, bool last = false) {
    if (session.unsent.empty()) return;
    WorkReply reply;
    reply.step = session.step;
    reply.member = session.member;
    reply.epoch = session.epoch;
    reply.results = std::move(session.unsent);
    reply.pose_steps = std::move(session.unsent_steps);
    reply.load =
        last ? ProcessLoad(session.unsent_busy) : WorkerLoad{session.unsent_busy, 0.0, 0.0};
    session.unsent.clear();
    session.unsent_steps.clear();
    session.unsent_busy = 0.0;
    Push(session, std::move(reply));
  }

  void FinishStep(const std::shared_ptr<Session>& pointer) {
    Session& session = *pointer;
    FlushResults(session, /*last=*/true);
    session.finished_step = session.step;
    session.phase = Session::Phase::kAwaitSync;
    ++session.step;
    Advance(pointer);
  }

  void ResendFinished(Session& session) {
    WorkReply reply;
    reply.step = *session.finished_step;
    reply.member = session.member;
    reply.epoch = session.epoch;
    reply.results = session.finished;
    reply.pose_steps = session.finished_steps;
    reply.load = ProcessLoad(0.0);
    Push(session, std::move(reply));
  }

  void DrainOutbox() {
    std::deque<Output> ready;
    {
      std::lock_guard lock(outbox_mutex);
      ready.swap(outbox);
    }
    for (Output& output : ready) {
      if (auto* stateless = std::get_if<StatelessOutput>(&output)) {
        if (!SendFrame(router, stateless->identity, true) || !SendFrame(router, stateless->bytes))
          spdlog::debug("worker: a WorkReply's client is gone");
        continue;
      }
      StatefulOutput& result = std::get<StatefulOutput>(output);
      auto it = sessions.find(result.session->run);
      if (it == sessions.end() || it->second != result.session)
        continue;  // the session was replaced
      Session& session = *result.session;
      if (session.phase != Session::Phase::kProcessing || result.step != session.step) continue;
      if (session.unsent.empty()) session.first_unsent = Clock::now();
      session.unsent.push_back(result.result);
      session.unsent_steps.push_back(result.pose_step);
      session.unsent_busy += result.busy_seconds;
      session.finished.push_back(result.result);
      session.finished_steps.push_back(result.pose_step);
      // Results go out in batches: the main robot hears progress (and so knows the worker is
      // alive) without paying an envelope per particle.
      if (session.unsent.size() >= 32 && session.outstanding > 1) FlushResults(session);
      if (--session.outstanding == 0) FinishStep(result.session);
    }
  }

  void FlushAged() {
    for (auto& [run, session] : sessions)
      if (!session->unsent.empty() &&
          Clock::now() - session->first_unsent > std::chrono::milliseconds(50))
        FlushResults(*session);
  }

  void DropLastMaps(std::uint64_t run) {
    std::lock_guard lock(last_maps_mutex);
    for (auto it = last_maps.begin(); it != last_maps.end();)
      it = it->first.first == run ? last_maps.erase(it) : std::next(it);
  }

  void ExpireSessions() {
    // A Stateless client that has gone quiet: forget its patches and maps.
    for (auto it = stateless_runs.begin(); it != stateless_runs.end();) {
      if (Clock::now() - it->second > options.session_idle && !sessions.contains(it->first)) {
        cache.Drop(it->first);
        DropLastMaps(it->first);
        it = stateless_runs.erase(it);
      } else {
        ++it;
      }
    }
    for (auto it = sessions.begin(); it != sessions.end();) {
      if (Clock::now() - it->second->last_heard > options.session_idle &&
          it->second->phase != Session::Phase::kProcessing) {
        spdlog::info(
            "worker: run {:016x} silent for {} s: session dropped", it->first,
            std::chrono::duration_cast<std::chrono::seconds>(options.session_idle).count());
        cache.Drop(it->first);
        it = sessions.erase(it);
      } else {
        ++it;
      }
    }
  }

  WorkerOptions options;
  zmq::context_t context;
  zmq::socket_t router;
  zmq::socket_t wake;
  std::string endpoint;
  PatchCache cache;
  std::uint64_t instance;
  std::uint64_t control_sequence = 0;
  std::atomic<std::uint64_t> stateless_sequence{0};
  std::map<std::uint64_t, std::shared_ptr<Session>> sessions;
  std::map<std::uint64_t, Clock::time_point> stateless_runs;  // last WorkPackage of each client run

  std::mutex task_mutex;
  std::condition_variable task_ready;
  std::deque<Task> tasks;
  std::deque<Task> inline_tasks;  // threads == 1: run by the I/O thread
  bool stopping = false;
  std::vector<std::thread> compute;

  std::mutex outbox_mutex;
  std::deque<Output> outbox;

  // Stateless: each (run, slot)'s last map, the likely start of its next WorkPackage.
  std::mutex last_maps_mutex;
  // A Stateless slot's last map here: the one made at step `made_at` (the result of a WorkReply),
  // or an assembled map that was never processed (kNotMade).
  struct LastMap {
    static constexpr std::uint64_t kNotMade = ~std::uint64_t{0};
    KeyedMap map;
    std::uint64_t made_at = kNotMade;
  };
  std::map<std::pair<std::uint64_t, std::uint32_t>, LastMap> last_maps;
};

void LogToStandardError(spdlog::level::level_enum level) {
  static std::once_flag once;
  std::call_once(once, [] { spdlog::set_default_logger(spdlog::stderr_color_mt("dgmap")); });
  spdlog::set_level(level);
}

WorkerServer::WorkerServer(const WorkerOptions& options) : impl_(std::make_unique<Impl>(options)) {}
WorkerServer::~WorkerServer() = default;
const std::string& WorkerServer::endpoint() const { return impl_->endpoint; }
void WorkerServer::Serve(const std::atomic<bool>& stop) { impl_->Serve(stop); }

}  // namespace dgmap::transport
