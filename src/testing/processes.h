#pragma once
// Process faults for tests: a child program whose output goes to a file and that a test can
// signal, kill (SIGKILL: the main robot dies without a word) and wait for with a bound; and
// Suspended, which SIGSTOPs a process (a worker that stops answering but keeps its TCP links) and
// SIGCONTs it when it goes out of scope. Everything is by pid; nothing outlives the test.

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace dgmap::testing {

class ChildProcess {
 public:
  // Starts `arguments` (arguments[0] is the program's path) with standard output and standard
  // error appended to `output` (created). The child gets SIGKILL if the test process dies.
  static ChildProcess Start(const std::vector<std::string>& arguments,
                            const std::filesystem::path& output) {
    std::vector<char*> argv;
    for (const std::string& argument : arguments) argv.push_back(const_cast<char*>(argument.c_str()));
    argv.push_back(nullptr);
    const std::string output_path = output.string();
    const pid_t parent = getpid();
    const pid_t pid = fork();
    if (pid < 0) throw std::runtime_error("fork failed");
    if (pid == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(127);
      const int fd = open(output_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) dup2(fd, 1), dup2(fd, 2);
      execv(argv[0], argv.data());
      _exit(127);
    }
    ChildProcess child;
    child.pid_ = pid;
    child.output_ = output;
    return child;
  }

  ChildProcess(ChildProcess&& other) noexcept
      : pid_(std::exchange(other.pid_, -1)), status_(other.status_), output_(other.output_) {}
  ChildProcess& operator=(ChildProcess&&) = delete;
  ~ChildProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }

  pid_t pid() const { return pid_; }
  void Signal(int signal) const {
    if (pid_ > 0) kill(pid_, signal);
  }

  // Waits at most `timeout` for the child to end; its wait status, or nothing if it still runs.
  std::optional<int> WaitFor(std::chrono::milliseconds timeout) {
    if (status_) return status_;
    const auto end = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        status_ = status;
        pid_ = -1;  // reaped: never signal that number again
        return status_;
      }
      if (std::chrono::steady_clock::now() >= end) return std::nullopt;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }

  // What it wrote so far.
  std::string Output() const {
    std::ifstream in(output_);
    std::ostringstream text;
    text << in.rdbuf();
    return text.str();
  }

 private:
  ChildProcess() = default;
  pid_t pid_ = -1;
  std::optional<int> status_;
  std::filesystem::path output_;
};

// SIGSTOP now, SIGCONT at the end of the scope (or at Continue()).
class Suspended {
 public:
  explicit Suspended(pid_t pid) : pid_(pid) { kill(pid_, SIGSTOP); }
  ~Suspended() { Continue(); }
  Suspended(const Suspended&) = delete;
  Suspended& operator=(const Suspended&) = delete;
  void Continue() {
    if (pid_ > 0) kill(std::exchange(pid_, -1), SIGCONT);
  }

 private:
  pid_t pid_;
};

// The resident set of a process in bytes (VmRSS of /proc/PID/status), 0 when it is gone.
inline std::size_t ResidentBytes(pid_t pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stoull(line.substr(6)) * 1024;
  return 0;
}

}  // namespace dgmap::testing
