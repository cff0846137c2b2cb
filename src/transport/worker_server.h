#pragma once
// The helping robot's side: `dgmap worker`. One ROUTER socket bound to the worker's endpoint
// takes Stateless WorkPackages from any number of main robots and the Stateful control messages;
// a Stateful session (one per main robot run) adds a SUB socket to that robot's broadcast and a
// PUSH socket to its recipient. A team of compute threads does the matching. The worker keeps
// nothing but its patch cache and the sessions the Stateful protocol gives it.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <memory>
#include <string>

#include <spdlog/common.h>

#include "transport/wire_codec.h"

namespace dgmap::transport {

struct WorkerOptions {
  std::string endpoint = "tcp://*:5600";            // to bind; a port of * picks a free one
  int threads = 1;                                  // compute threads
  std::size_t cache_bytes = std::size_t{32} << 20;  // patches kept beyond what maps hold
  DecodeLimits limits;
  // A Stateful session whose main robot has been silent this long is dropped.
  std::chrono::milliseconds session_idle{120000};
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

// Sends spdlog's default logger to standard error (standard output is the worker's endpoint line
// and the commands' results).
void LogToStandardError(spdlog::level::level_enum level = spdlog::level::info);

}  // namespace dgmap::transport
