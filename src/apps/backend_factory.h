#pragma once
// Chooses the matching back end from the distributed parameters (mode, workers, local_workers,
// split) and starts the worker processes of --spawn-workers.

#include <filesystem>
#include <functional>
#include <memory>

#include <nlohmann/json.hpp>

#include "config/parameters.h"
#include "filter/matching_backend.h"

namespace dgmap::apps {

struct BackendHandle {
  // Whatever must outlive the back end (spawned worker processes, …). Declared first so that it
  // is destroyed last: the back end says goodbye to its workers before they are stopped.
  std::shared_ptr<void> resources;
  std::unique_ptr<filter::MatchingBackend> backend;
  // Traffic and load figures for stats.json (empty for back ends without any).
  std::function<nlohmann::json()> accounting;
};

// Throws config::ParameterError for a mode this build cannot run or inconsistent settings, and
// std::runtime_error when a spawned worker does not start. The spawned workers run
// `worker_program worker …`; empty: $DGMAP_WORKER_PROGRAM, else this program (the ROS node, which
// is not `dgmap`, names it).
BackendHandle MakeBackend(const config::Parameters& parameters, int spawn_workers,
                          const std::filesystem::path& worker_program = {});

}  // namespace dgmap::apps
