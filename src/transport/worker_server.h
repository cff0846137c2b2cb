#pragma once
// The helping robot's side: `dgmap worker`, the thin loop around the worker's protocol. One
// ROUTER link bound to the worker's endpoint takes Stateless WorkPackages from any number of main
// robots and the Stateful control messages; each Stateful session (one per main robot run, a
// WorkerSession) adds a SUB link to that robot's broadcast and a PUSH link to its recipient. The
// matching runs on the process's ThreadPool. The worker keeps nothing but its patch cache, each
// Stateless run's last maps and the sessions.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <memory>
#include <string>

#include "security/link_security.h"
#include "transport/codec.h"

namespace dgmap::transport {

// What a worker holds for its peers, per peer (its key) and in all (docs/SECURITY.md, "Budgets").
// Past one, a WorkPackage or StartPackage is answered Busy and its main robot matches elsewhere.
struct WorkerBudgets {
  std::size_t sessions_per_peer = 4, sessions = 16;  // Stateful sessions
  std::size_t runs_per_peer = 16, runs = 64;         // runs it keeps anything for
  std::size_t queued_per_peer = 8, queued = 32;      // WorkPackages waiting for a thread
  std::size_t queued_bytes = std::size_t{64} << 20;  // … their bytes, in all (half per peer)
  // The patches alive in the process (shared ones once) and the tables of the maps it keeps:
  // past this, Stateless last maps are dropped (the biggest run's first), then work is refused.
  std::size_t map_bytes = std::size_t{1} << 30;
};

struct WorkerOptions {
  std::string endpoint = "tcp://*:5600";            // to bind; a port of * picks a free one
  int threads = 1;                                  // compute threads
  std::size_t cache_bytes = std::size_t{32} << 20;  // patches kept beyond what maps hold
  DecodeLimits limits;
  // A session (or a Stateless run's maps) whose main robot has been silent this long is dropped;
  // a live main robot pings every heartbeat interval (1 s) when it sends nothing else.
  std::chrono::milliseconds session_idle{10000};
  // A WorkPackage still queued this long after it came is skipped: its main robot's request
  // timeout (2 s by default) has passed, and it has asked again or elsewhere.
  std::chrono::milliseconds package_deadline{2000};
  // CURVE with the main robots' keys it accepts, or plaintext (docs/SECURITY.md).
  security::LinkSecurity security;
  WorkerBudgets budgets;
};

class WorkerServer {
 public:
  // Binds the endpoint (throws zmq::error_t when it cannot).
  explicit WorkerServer(const WorkerOptions& options);
  ~WorkerServer();
  WorkerServer(const WorkerServer&) = delete;
  WorkerServer& operator=(const WorkerServer&) = delete;

  // The endpoint as bound, with the port resolved.
  const std::string& endpoint() const;

  // Serves until `stop` becomes true (checked every few milliseconds).
  void Serve(const std::atomic<bool>& stop);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dgmap::transport
