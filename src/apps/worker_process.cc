#include "apps/worker_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <thread>

namespace dgmap::apps {
namespace {

constexpr std::string_view kListening = "listening on ";

}  // namespace

WorkerProcess WorkerProcess::Spawn(const std::filesystem::path& program,
                                   const SpawnOptions& options) {
  // Everything the child needs is prepared before fork: after it only async-signal-safe calls.
  std::vector<std::string> arguments = options.prefix;
  arguments.push_back(program.string());
  arguments.push_back("worker");
  arguments.push_back("--endpoint");
  arguments.push_back("tcp://" + options.host + ":" + options.port);
  arguments.insert(arguments.end(), options.extra.begin(), options.extra.end());
  const std::chrono::milliseconds timeout = options.timeout;
  std::vector<char*> argv;
  for (std::string& argument : arguments) argv.push_back(argument.data());
  argv.push_back(nullptr);

  int out[2];
  if (pipe2(out, O_CLOEXEC) != 0)
    throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) {
    close(out[0]);
    close(out[1]);
    throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  }
  if (pid == 0) {
    // A worker must not outlive the run that spawned it, even if that run crashes.
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() != parent) _exit(127);
    dup2(out[1], STDOUT_FILENO);
    execvp(argv[0], argv.data());
    _exit(127);
  }
  close(out[1]);
  WorkerProcess process;
  process.pid_ = pid;
  // Read the first line ("dgmap worker: listening on tcp://…") within the timeout.
  std::string line;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (line.find('\n') == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    pollfd item{out[0], POLLIN, 0};
    if (left.count() <= 0 || poll(&item, 1, static_cast<int>(left.count())) <= 0) break;
    char buffer[256];
    const ssize_t n = read(out[0], buffer, sizeof buffer);
    if (n <= 0) break;
    line.append(buffer, static_cast<std::size_t>(n));
  }
  close(out[0]);
  const auto at = line.find(kListening);
  const auto end = line.find('\n');
  if (at == std::string::npos || end == std::string::npos) {
    process.Stop(std::chrono::milliseconds(200));
    throw std::runtime_error("worker " + program.string() + " did not report its endpoint (got '" +
                             line + "')");
  }
  process.endpoint_ = line.substr(at + kListening.size(), end - at - kListening.size());
  return process;
}

WorkerProcess::WorkerProcess(WorkerProcess&& other) noexcept
    : pid_(other.pid_), endpoint_(std::move(other.endpoint_)) {
  other.pid_ = -1;
}

WorkerProcess& WorkerProcess::operator=(WorkerProcess&& other) noexcept {
  if (this != &other) {
    Stop();
    pid_ = other.pid_;
    endpoint_ = std::move(other.endpoint_);
    other.pid_ = -1;
  }
  return *this;
}

WorkerProcess::~WorkerProcess() { Stop(); }

bool WorkerProcess::Alive() {
  if (pid_ <= 0) return false;
  int status = 0;
  if (waitpid(pid_, &status, WNOHANG) == 0) return true;
  pid_ = -1;  // reaped: never signal that number again
  return false;
}

void WorkerProcess::Stop(std::chrono::milliseconds grace) {
  if (pid_ <= 0) return;
  kill(pid_, SIGTERM);
  const auto deadline = std::chrono::steady_clock::now() + grace;
  int status = 0;
  while (waitpid(pid_, &status, WNOHANG) == 0) {
    if (std::chrono::steady_clock::now() > deadline) {
      kill(pid_, SIGKILL);
      waitpid(pid_, &status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  pid_ = -1;
}

void WorkerProcess::Kill() {
  if (pid_ <= 0) return;
  kill(pid_, SIGKILL);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
}

std::filesystem::path SelfExecutable() { return std::filesystem::read_symlink("/proc/self/exe"); }

}  // namespace dgmap::apps
