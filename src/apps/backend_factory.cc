#include "apps/backend_factory.h"

#include <cstdlib>

#include "apps/worker_process.h"

#include "transport/distributed_backend.h"
#include "transport/link.h"
#include "transport/threads_backend.h"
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

}  // namespace

BackendHandle MakeBackend(const config::Parameters& parameters, int spawn_workers) {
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
      auto backend = std::make_unique<transport::ThreadsBackend>(distributed.local_workers);
      const int threads = backend->threads();
      handle.accounting = [threads] {
        return nlohmann::json{{"architecture", "threads"}, {"threads", threads}};
      };
      handle.backend = std::move(backend);
    }
    return handle;
  }
  if (spawn_workers < 0) throw config::ParameterError("--spawn-workers must not be negative");
  std::vector<std::string> endpoints = distributed.workers;
  if (endpoints.empty() && spawn_workers == 0 && distributed.local_workers == 0)
    throw config::ParameterError(
        "mode " + mode +
        " needs workers: --workers EP1,EP2, --spawn-workers K or --local-workers L");
  if (distributed.mode == config::Mode::kStateful && !distributed.split.empty() &&
      distributed.split.size() != endpoints.size() + static_cast<std::size_t>(spawn_workers))
    throw config::ParameterError("--split has " + std::to_string(distributed.split.size()) +
                                 " counts for " + std::to_string(endpoints.size() + spawn_workers) +
                                 " workers");
  transport::LogToStandardError(spdlog::level::warn);
  transport::KeepFreedMemory();
  auto spawned = std::make_shared<std::vector<WorkerProcess>>();
  SpawnOptions spawn;
  spawn.extra = {"--threads", "1", "--quiet"};
  for (int k = 0; k < spawn_workers; ++k) {
    spawned->push_back(WorkerProcess::Spawn(WorkerProgram(), spawn));
    endpoints.push_back(spawned->back().endpoint());
  }
  handle.resources = spawned;
  std::unique_ptr<transport::DistributedBackend> backend;
  if (distributed.mode == config::Mode::kStateless) {
    transport::StatelessOptions options;
    options.endpoints = endpoints;
    options.local_threads = distributed.local_workers;
    backend = transport::MakeBackend(options);
  } else {
    transport::StatefulOptions options;
    options.endpoints = endpoints;
    options.local_threads = distributed.local_workers;
    options.split = distributed.split;
    backend = transport::MakeBackend(options);
  }
  const transport::DistributedBackend* raw = backend.get();
  handle.accounting = [raw, spawned] { return WithSpawned(raw->AccountingJson(), *spawned); };
  handle.backend = std::move(backend);
  return handle;
}

}  // namespace dgmap::apps
