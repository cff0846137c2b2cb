#pragma once
// Chooses the matching back end from the distributed parameters (mode, workers, local_workers).

#include <functional>
#include <memory>

#include <nlohmann/json.hpp>

#include "config/parameters.h"
#include "filter/matching_backend.h"

namespace dgmap::apps {

struct BackendHandle {
  std::unique_ptr<filter::MatchingBackend> backend;
  // Traffic and load figures for stats.json (empty for back ends without any).
  std::function<nlohmann::json()> accounting;
  // Whatever else must live as long as the back end (spawned worker processes, …).
  std::shared_ptr<void> resources;
};

// Throws config::ParameterError for a mode this build cannot run.
BackendHandle MakeBackend(const config::Parameters& parameters, int spawn_workers);

}  // namespace dgmap::apps
