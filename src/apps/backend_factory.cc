#include "apps/backend_factory.h"

namespace dgmap::apps {

BackendHandle MakeBackend(const config::Parameters& parameters, int spawn_workers) {
  const config::DistributedOptions& distributed = parameters.distributed;
  BackendHandle handle;
  if (distributed.mode == "classical") {
    if (spawn_workers > 0 || !distributed.workers.empty())
      throw config::ParameterError("mode classical takes no workers; use --mode stateless or stateful");
    handle.backend = std::make_unique<filter::InProcessBackend>();
    return handle;
  }
  throw config::ParameterError("mode '" + distributed.mode + "' is not available in this build");
}

}  // namespace dgmap::apps
