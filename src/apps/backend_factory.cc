#include "apps/backend_factory.h"

#include <malloc.h>

#include <cstdlib>
#include <optional>

#include <spdlog/spdlog.h>

#include "apps/process_setup.h"
#include "apps/worker_process.h"
#include "filter/threads_backend.h"
#include "security/link_security.h"
#include "transport/distributed_backend.h"
#include "transport/link.h"
#include "transport/worker_server.h"

namespace dgmap::apps {
namespace {

// The program to spawn workers with: this one (it is `dgmap`), or $DGMAP_WORKER_PROGRAM.
std::filesystem::path WorkerProgram() {
  if (const char* program = std::getenv("DGMAP_WORKER_PROGRAM");
      program != nullptr && *program != '\0')
    return program;
  return SelfExecutable();
}

// The PIDs of --spawn-workers' processes, so that a test can check they are gone afterwards.
nlohmann::json WithSpawned(nlohmann::json accounting, const std::vector<WorkerProcess>& spawned) {
  nlohmann::json pids = nlohmann::json::array();
  for (const WorkerProcess& worker : spawned) pids.push_back(worker.pid());
  accounting["spawned_worker_pids"] = pids;
  return accounting;
}

using security::MainLinks;

// The typed security of the links (security::MainLinks) from the parameters; refuses (fail closed)
// a main robot with workers to talk to and neither keys nor `insecure`.
MainLinks SecureLinks(const config::Parameters& parameters, int spawn_workers) {
  MainLinks links;
  try {
    links =
        security::MainLinkSecurity({parameters.security.secret_key, parameters.security.insecure,
                                    parameters.distributed.workers, spawn_workers});
  } catch (const security::SecurityConfigError& error) {
    throw config::ParameterError(error.what());
  } catch (const security::KeyError& error) {
    throw config::ParameterError(error.what());
  }
  if (parameters.security.insecure) spdlog::warn("{}", security::InsecureWarning("main robot"));
  return links;
}

// Starts the workers of --spawn-workers, with throwaway keys unless the links are plaintext, and
// adds them to `links`. Each worker has read its keys when it reports its endpoint, so the keys'
// directory is gone when this returns: no secret key stays on disk.
std::vector<WorkerProcess> SpawnWorkers(int count, const std::filesystem::path& program,
                                        MainLinks& links) {
  std::vector<WorkerProcess> spawned;
  if (count <= 0) return spawned;
  std::optional<security::ThrowawayKeys> keys;
  if (links.security.curve()) keys.emplace(*links.security.own, count);
  std::vector<security::AllowedKey> allowed = links.security.allowed.keys();
  for (int k = 0; k < count; ++k) {
    SpawnOptions spawn;
    spawn.extra = {"--threads", "1", "--quiet"};
    security::WorkerAddress worker;
    if (keys) {
      const std::vector<std::string> key_arguments = keys->WorkerArguments(k);
      spawn.extra.insert(spawn.extra.end(), key_arguments.begin(), key_arguments.end());
      worker.key = keys->worker_key(k).public_key();
      worker.key_name = "spawned-worker-" + std::to_string(k);
      allowed.push_back({*worker.key, worker.key_name, {}});
    } else {
      spawn.extra.push_back("--insecure");
    }
    spawned.push_back(WorkerProcess::Spawn(program, spawn));
    worker.endpoint = spawned.back().endpoint();
    links.workers.push_back(std::move(worker));
  }
  links.security.allowed = security::AllowList(std::move(allowed));
  return spawned;
}

}  // namespace

BackendHandle MakeBackend(const config::Parameters& parameters, int spawn_workers,
                          const std::filesystem::path& worker_program) {
  const config::DistributedOptions& distributed = parameters.distributed;
  const std::string mode(config::ModeName(distributed.mode));
  BackendHandle handle;
  if (distributed.mode == config::Mode::kClassical || distributed.mode == config::Mode::kThreads) {
    if (spawn_workers > 0 || !distributed.workers.empty())
      throw config::ParameterError("mode " + mode +
                                   " takes no workers; use --mode stateless or stateful");
    if (distributed.mode == config::Mode::kClassical) {
      handle.backend = std::make_unique<filter::InProcessBackend>();
    } else {
      // One malloc arena for the process: the matching threads allocate little (patches come
      // from one pool), and a second thread's own arena added 2.6 MB to the peak (Intel, N = 30:
      // 93.3 MB, 90.7 MB with one arena, the same time within noise and the same bits).
      mallopt(M_ARENA_MAX, 1);
      auto backend = std::make_unique<filter::ThreadsBackend>(distributed.local_workers);
      const int threads = backend->threads();
      handle.accounting = [threads] {
        return nlohmann::json{{"architecture", "threads"}, {"threads", threads}};
      };
      handle.backend = std::move(backend);
    }
    return handle;
  }
  if (spawn_workers < 0) throw config::ParameterError("--spawn-workers must not be negative");
  if (distributed.workers.empty() && spawn_workers == 0 && distributed.local_workers == 0)
    throw config::ParameterError(
        "mode " + mode +
        " needs workers: --workers EP1,EP2, --spawn-workers K or --local-workers L");
  if (distributed.mode == config::Mode::kStateful && !distributed.split.empty() &&
      distributed.split.size() !=
          distributed.workers.size() + static_cast<std::size_t>(spawn_workers))
    throw config::ParameterError(
        "--split has " + std::to_string(distributed.split.size()) + " counts for " +
        std::to_string(distributed.workers.size() + static_cast<std::size_t>(spawn_workers)) +
        " workers");
  LogToStandardError(spdlog::level::warn);
  KeepFreedMemory();
  MainLinks links = SecureLinks(parameters, spawn_workers);
  auto spawned = std::make_shared<std::vector<WorkerProcess>>(
      SpawnWorkers(spawn_workers, worker_program.empty() ? WorkerProgram() : worker_program, links));
  handle.resources = spawned;
  std::vector<std::string> endpoints;
  for (const security::WorkerAddress& worker : links.workers) endpoints.push_back(worker.endpoint);
  transport::MainSecurity security{links.security, {}};
  for (const security::WorkerAddress& worker : links.workers)
    if (worker.key) security.worker_keys.push_back(*worker.key);
  std::unique_ptr<transport::DistributedBackend> backend;
  if (distributed.mode == config::Mode::kStateless) {
    transport::StatelessOptions options;
    options.endpoints = endpoints;
    options.security = security;
    options.local_threads = distributed.local_workers;
    options.heartbeat = std::chrono::milliseconds(distributed.heartbeat_ms);
    backend = transport::MakeBackend(options);
  } else {
    transport::StatefulOptions options;
    options.endpoints = endpoints;
    options.security = security;
    options.local_threads = distributed.local_workers;
    options.heartbeat = std::chrono::milliseconds(distributed.heartbeat_ms);
    options.split = distributed.split;
    backend = transport::MakeBackend(options);
  }
  const transport::DistributedBackend* raw = backend.get();
  handle.accounting = [raw, spawned] { return WithSpawned(raw->AccountingJson(), *spawned); };
  handle.backend = std::move(backend);
  return handle;
}

}  // namespace dgmap::apps
