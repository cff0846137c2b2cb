#pragma once
// Starting and stopping `dgmap worker` processes on this computer (`--spawn-workers`, tests and
// benchmarks). A worker binds a free port and prints the endpoint it bound on its first line of
// standard output, which is how the parent learns it without racing for a port.

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

namespace dgmap::apps {

struct SpawnOptions {
  std::vector<std::string> extra;   // more worker arguments (--threads 2, --quiet, …)
  std::string host = "127.0.0.1";   // the address to bind
  std::string port = "*";           // * : a free one
  std::vector<std::string> prefix;  // a command to run the worker under, e.g. ip netns exec NS
  std::chrono::milliseconds timeout = std::chrono::seconds(20);
};

class WorkerProcess {
 public:
  // Runs `[prefix…] program worker --endpoint tcp://HOST:PORT [extra…]` and waits until it reports
  // its endpoint. Throws std::runtime_error when it does not start in time.
  static WorkerProcess Spawn(const std::filesystem::path& program,
                             const SpawnOptions& options = {});

  WorkerProcess(WorkerProcess&& other) noexcept;
  WorkerProcess& operator=(WorkerProcess&& other) noexcept;
  ~WorkerProcess();

  pid_t pid() const { return pid_; }
  const std::string& endpoint() const { return endpoint_; }
  // Still running (reaps it if it has ended).
  bool Alive();

  // SIGTERM, then SIGKILL if it has not ended after `grace`; reaps the process.
  void Stop(std::chrono::milliseconds grace = std::chrono::seconds(2));
  // SIGKILL at once (tests: a worker that dies without a word).
  void Kill();

 private:
  WorkerProcess() = default;
  pid_t pid_ = -1;
  std::string endpoint_;
};

// This program's own executable (for spawning workers from `dgmap run`).
std::filesystem::path SelfExecutable();

}  // namespace dgmap::apps
